<?xml version="1.0" encoding="utf-8"?>
<!--
  skinrender skin chart: six flat skin patches, Fitzpatrick types I-VI (light to dark,
  row-major from top left), under a D65 rectangular area light, seen by a perspective camera.
  Needs no external asset.  Render it with `skinrender render scenes/skin_chart.xml -o OUT`
  or `skinrender demo`; load it in Python with skinrender.render.scene.load_scene, which
  registers the `skin` BSDF and the `prb_fwd` integrator first.

  Parameters (override with mi.load_file(path, name=value) / load_scene(path, name=value)):
    spp, res_w, res_h, max_depth   samples per pixel, film size in pixels, path length
    melanin_1 .. melanin_6         epidermal melanin volume fraction of patch 1..6.  The defaults are
                                   skinrender.optics.lut.FITZPATRICK_MELANIN (callers of load_scene pass
                                   those values via skinrender.render.scene.chart_overrides(); a test
                                   checks the two agree)
    blood, so2                     dermal blood volume fraction and its oxygen saturation (baseline)
    perfusion                      perfusion texture value, 0..1 (uniform on the chart)
    amplitude                      relative blood change per unit pulse:
                                   blood(t) = blood * (1 + amplitude * perfusion * pulse(t)).
                                   load_scene sets it to skinrender.physio.blood.DEFAULT_AMPLITUDE
                                   unless the caller gives one (render: amplitude or param flags); the
                                   default below is that value (a test checks the two agree)
    roughness                      surface roughness of the skin's specular interface
    light_scale                    scale of the D65 radiance
  The pulse-driven parameters are "skin_1.pulse" .. "skin_6.pulse" (mi.traverse keys).
  Every object has an id so that parameter keys are stable between runs.
  Integrator: Mitsuba's prb with rr_depth > max_depth (no Russian roulette, so sampling does not
  depend on albedo); skinrender's sequence renderer uses prb_fwd with the same max_depth.
-->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="res_w" value="128"/>
    <default name="res_h" value="96"/>
    <default name="max_depth" value="4"/>
    <!-- Fitzpatrick I-VI epidermal melanosome volume fractions: skinrender.optics.layers.FITZPATRICK_MELANIN,
         points in the ranges of S. L. Jacques, "Skin Optics", OMLC News, Jan 1998, Sec. 1.2. -->
    <default name="melanin_1" value="0.02"/>
    <default name="melanin_2" value="0.05"/>
    <default name="melanin_3" value="0.11"/>
    <default name="melanin_4" value="0.16"/>
    <default name="melanin_5" value="0.25"/>
    <default name="melanin_6" value="0.40"/>
    <default name="blood" value="0.01"/>
    <default name="so2" value="0.75"/>
    <default name="perfusion" value="1.0"/>
    <default name="amplitude" value="0.01"/>
    <default name="roughness" value="0.35"/>
    <default name="light_scale" value="8"/>

    <integrator type="prb" id="integrator">
        <integer name="max_depth" value="$max_depth"/>
        <integer name="rr_depth" value="64"/>
    </integrator>

    <sensor type="perspective" id="camera">
        <float name="fov" value="35"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <lookat origin="0, 0, 5" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent" id="sampler">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm" id="film">
            <integer name="width" value="$res_w"/>
            <integer name="height" value="$res_h"/>
            <string name="pixel_format" value="rgb"/>
            <rfilter type="box" id="rfilter"/>
        </film>
    </sensor>

    <!-- D65 area light (CIE standard illuminant D65, Mitsuba's built-in `d65` spectrum), above the camera. -->
    <shape type="rectangle" id="light">
        <transform name="to_world">
            <scale value="1.5"/>
            <lookat origin="0, 2.5, 4" target="0, 0, 0" up="0, 0, -1"/>
        </transform>
        <emitter type="area" id="light_emitter">
            <texture type="d65" name="radiance" id="light_d65">
                <float name="scale" value="$light_scale"/>
            </texture>
        </emitter>
    </shape>

    <!-- Patch 1: Fitzpatrick type I -->
    <bsdf type="skin" id="skin_1">
        <float name="melanin" value="$melanin_1"/>
        <float name="blood" value="$blood"/>
        <float name="so2" value="$so2"/>
        <float name="perfusion" value="$perfusion"/>
        <float name="roughness" value="$roughness"/>
        <float name="amplitude" value="$amplitude"/>
        <float name="pulse" value="0"/>
    </bsdf>
    <shape type="rectangle" id="patch_1">
        <transform name="to_world">
            <scale value="0.42"/>
            <translate x="-1.0" y="0.5" z="0"/>
        </transform>
        <ref id="skin_1"/>
    </shape>
    <!-- Patch 2: Fitzpatrick type II -->
    <bsdf type="skin" id="skin_2">
        <float name="melanin" value="$melanin_2"/>
        <float name="blood" value="$blood"/>
        <float name="so2" value="$so2"/>
        <float name="perfusion" value="$perfusion"/>
        <float name="roughness" value="$roughness"/>
        <float name="amplitude" value="$amplitude"/>
        <float name="pulse" value="0"/>
    </bsdf>
    <shape type="rectangle" id="patch_2">
        <transform name="to_world">
            <scale value="0.42"/>
            <translate x="0.0" y="0.5" z="0"/>
        </transform>
        <ref id="skin_2"/>
    </shape>
    <!-- Patch 3: Fitzpatrick type III -->
    <bsdf type="skin" id="skin_3">
        <float name="melanin" value="$melanin_3"/>
        <float name="blood" value="$blood"/>
        <float name="so2" value="$so2"/>
        <float name="perfusion" value="$perfusion"/>
        <float name="roughness" value="$roughness"/>
        <float name="amplitude" value="$amplitude"/>
        <float name="pulse" value="0"/>
    </bsdf>
    <shape type="rectangle" id="patch_3">
        <transform name="to_world">
            <scale value="0.42"/>
            <translate x="1.0" y="0.5" z="0"/>
        </transform>
        <ref id="skin_3"/>
    </shape>
    <!-- Patch 4: Fitzpatrick type IV -->
    <bsdf type="skin" id="skin_4">
        <float name="melanin" value="$melanin_4"/>
        <float name="blood" value="$blood"/>
        <float name="so2" value="$so2"/>
        <float name="perfusion" value="$perfusion"/>
        <float name="roughness" value="$roughness"/>
        <float name="amplitude" value="$amplitude"/>
        <float name="pulse" value="0"/>
    </bsdf>
    <shape type="rectangle" id="patch_4">
        <transform name="to_world">
            <scale value="0.42"/>
            <translate x="-1.0" y="-0.5" z="0"/>
        </transform>
        <ref id="skin_4"/>
    </shape>
    <!-- Patch 5: Fitzpatrick type V -->
    <bsdf type="skin" id="skin_5">
        <float name="melanin" value="$melanin_5"/>
        <float name="blood" value="$blood"/>
        <float name="so2" value="$so2"/>
        <float name="perfusion" value="$perfusion"/>
        <float name="roughness" value="$roughness"/>
        <float name="amplitude" value="$amplitude"/>
        <float name="pulse" value="0"/>
    </bsdf>
    <shape type="rectangle" id="patch_5">
        <transform name="to_world">
            <scale value="0.42"/>
            <translate x="0.0" y="-0.5" z="0"/>
        </transform>
        <ref id="skin_5"/>
    </shape>
    <!-- Patch 6: Fitzpatrick type VI -->
    <bsdf type="skin" id="skin_6">
        <float name="melanin" value="$melanin_6"/>
        <float name="blood" value="$blood"/>
        <float name="so2" value="$so2"/>
        <float name="perfusion" value="$perfusion"/>
        <float name="roughness" value="$roughness"/>
        <float name="amplitude" value="$amplitude"/>
        <float name="pulse" value="0"/>
    </bsdf>
    <shape type="rectangle" id="patch_6">
        <transform name="to_world">
            <scale value="0.42"/>
            <translate x="1.0" y="-0.5" z="0"/>
        </transform>
        <ref id="skin_6"/>
    </shape>
</scene>
