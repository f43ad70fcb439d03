"""skinrender.render.mesh: numpy triangle meshes as Mitsuba meshes."""

import numpy as np
import pytest

from skinrender.errors import SkinrenderError
from tests.helpers import QUAD_FACES, QUAD_NORMALS, QUAD_POSITIONS_M, QUAD_UV

pytestmark = pytest.mark.render

POSITIONS_M, FACES, NORMALS, UV = QUAD_POSITIONS_M, QUAD_FACES, QUAD_NORMALS, QUAD_UV


@pytest.fixture(scope="module")
def mi(mitsuba_module):
    return mitsuba_module


def test_mesh_holds_the_arrays_with_mitsubas_v(mi):
    from skinrender.render.mesh import mitsuba_mesh

    m = mitsuba_mesh(POSITIONS_M, FACES, NORMALS, UV, name="quad")
    assert (m.vertex_count(), m.face_count()) == (4, 2)
    p = mi.traverse(m)
    np.testing.assert_array_equal(np.array(p["vertex_positions"]).reshape(-1, 3), POSITIONS_M)
    np.testing.assert_array_equal(np.array(p["faces"]).reshape(-1, 3), FACES)
    np.testing.assert_array_equal(np.array(p["vertex_texcoords"]).reshape(-1, 2), np.c_[UV[:, 0], 1 - UV[:, 1]])


def test_mesh_refuses_mismatched_arrays():
    from skinrender.render.mesh import mitsuba_mesh

    with pytest.raises(SkinrenderError, match=r"normals has shape \(3, 3\); expected \(4, 3\)"):
        mitsuba_mesh(POSITIONS_M, FACES, NORMALS[:3], UV)
    with pytest.raises(SkinrenderError, match="faces"):
        mitsuba_mesh(POSITIONS_M, FACES[:, :2], NORMALS, UV)
