"""skinrender.render.raycast: first-hit ray casts against a numpy triangle mesh."""

import numpy as np
import pytest

from tests.helpers import QUAD_FACES, QUAD_NORMALS, QUAD_POSITIONS_M, QUAD_UV

pytestmark = pytest.mark.render

POSITIONS_M, FACES, NORMALS, UV = QUAD_POSITIONS_M, QUAD_FACES, QUAD_NORMALS, QUAD_UV


@pytest.fixture(scope="module")
def mi(mitsuba_module):
    return mitsuba_module


def test_ray_casts_hit_where_the_geometry_is(mi):
    from skinrender.render.raycast import MeshRayCaster

    caster = MeshRayCaster(POSITIONS_M, FACES, NORMALS, UV)
    origins = np.array([[0.25, 0.75, 2.0], [0.5, 0.5, 3.0], [2.0, 2.0, 2.0]])
    down = np.tile([0.0, 0.0, -1.0], (3, 1))
    hit = caster.cast(origins, down)
    assert hit["valid"].tolist() == [True, True, False]
    np.testing.assert_allclose(hit["t"][:2], [2.0, 3.0], atol=1e-5)
    assert hit["t"][2] == np.inf
    np.testing.assert_allclose(hit["uv"][0], [0.25, 0.25], atol=1e-5)  # Mitsuba's v = 1 - 0.75
    np.testing.assert_allclose(hit["n"][0], [0.0, 0.0, 1.0], atol=1e-6)
    short = caster.cast(np.array([0.5, 0.5, 3.0]), down[:1], tmax=np.array([1.0]))
    assert not short["valid"][0]
