<?xml version="1.0" encoding="utf-8"?>
<!--
  skinrender head template: a scan avatar with chromophore maps in UV space, a key and a fill area
  light and a constant ambient, all with CIE D65 spectra.  `skinrender render-avatar BUNDLE.json -o DIR`
  fills it in from an avatar bundle (skinrender.avatar.render): it writes the bundle's mesh as
  DIR/avatar_mesh.ply (metres, +Y up, UV seams kept) and sets every parameter below from the bundle,
  the camera preset and the light preset.  By hand:

      skinrender render scenes/head_template.xml -o out/head
          (double-dash)param mesh=/data/head.ply   (double-dash)param texture=/data/head.png
          (double-dash)param melanin_map=/data/melanin.exr   (double-dash)param blood_map=/data/blood.exr
          (double-dash)param perfusion_map=/data/perfusion.exr   (double-dash)param skin_mask_map=/data/skin.exr
      (XML comments cannot contain two hyphens in a row, hence "(double-dash)" for the option prefix)

  Relative paths are resolved against this file's folder.  skinrender checks that every referenced
  file exists before Mitsuba loads the scene.

  Parameters:
    mesh            PLY mesh of the head, metres, +Y up, with per-vertex UVs (Mitsuba convention, v = 0 at
                    the texture's top row) and normals
    texture         the scan's sRGB colour texture: albedo of the non-skin texels (hair, eyes, lips, clothes)
    melanin_map     epidermal melanin volume fraction per texel, 0..1 (single-channel EXR or PNG)
    blood_map       baseline dermal blood volume fraction per texel, 0..1
    perfusion_map   pulsatile weight per texel, 0..1 (high on forehead and cheeks, low on eyes and lips)
    skin_mask_map   1 = skin, 0 = not skin: the weight of the skin BSDF in the blend; the pulse only
                    reaches skin (the diffuse texture BSDF of the non-skin texels has no pulse)
    so2             baseline oxygen saturation of the dermal blood (uniform)
    amplitude       relative blood change per unit pulse: blood(uv, t) = blood_map(uv) *
                    (1 + amplitude * perfusion_map(uv) * pulse(t)); load_scene sets it to
                    skinrender.physio.blood.DEFAULT_AMPLITUDE unless the caller gives one (the
                    default below is that value; a test checks the two agree)
    roughness       GGX roughness of the skin surface
    spp, res_w, res_h, max_depth                   as in skin_chart.xml
    cam_x, cam_y, cam_z, target_x, target_y, target_z, up_x, up_y, up_z, fov
                    camera (metres; vertical field of view in degrees)
    key_x, key_y, key_z, key_half_m, key_scale      key light: square of side 2 key_half_m at key_*, facing
                                                    the target, radiance key_scale x D65
    fill_x, fill_y, fill_z, fill_half_m, fill_scale fill light, the same
    ambient_scale   constant environment radiance, x D65 (also the backdrop seen behind the head)
  Maps are read with raw="true" (physical values, no sRGB decoding) and bilinear filtering; the
  colour texture is sRGB-decoded and spectrally upsampled by Mitsuba.
  The pulse-driven parameter is "face_skin.pulse".  Every object has an id so parameter keys are stable.
-->
<scene version="3.0.0">
    <default name="mesh" value="head.ply"/>
    <default name="texture" value="head.png"/>
    <default name="melanin_map" value="melanin.exr"/>
    <default name="blood_map" value="blood.exr"/>
    <default name="perfusion_map" value="perfusion.exr"/>
    <default name="skin_mask_map" value="skin_mask.exr"/>
    <default name="so2" value="0.75"/>
    <default name="amplitude" value="0.01"/>
    <default name="roughness" value="0.35"/>
    <default name="spp" value="64"/>
    <default name="res_w" value="256"/>
    <default name="res_h" value="256"/>
    <default name="max_depth" value="3"/>
    <default name="cam_x" value="0"/>
    <default name="cam_y" value="0"/>
    <default name="cam_z" value="0.6"/>
    <default name="target_x" value="0"/>
    <default name="target_y" value="0"/>
    <default name="target_z" value="0"/>
    <default name="up_x" value="0"/>
    <default name="up_y" value="1"/>
    <default name="up_z" value="0"/>
    <default name="fov" value="30"/>
    <default name="key_x" value="-0.4"/>
    <default name="key_y" value="0.35"/>
    <default name="key_z" value="0.6"/>
    <default name="key_half_m" value="0.15"/>
    <default name="key_scale" value="28"/>
    <default name="fill_x" value="0.5"/>
    <default name="fill_y" value="0.05"/>
    <default name="fill_z" value="0.6"/>
    <default name="fill_half_m" value="0.25"/>
    <default name="fill_scale" value="4"/>
    <default name="ambient_scale" value="0.3"/>

    <integrator type="prb" id="integrator">
        <integer name="max_depth" value="$max_depth"/>
        <integer name="rr_depth" value="64"/>
    </integrator>

    <sensor type="perspective" id="camera">
        <float name="fov" value="$fov"/>
        <string name="fov_axis" value="y"/>
        <float name="near_clip" value="0.01"/>
        <transform name="to_world">
            <lookat origin="$cam_x, $cam_y, $cam_z" target="$target_x, $target_y, $target_z" up="$up_x, $up_y, $up_z"/>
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

    <!-- Key and fill: area lights with CIE standard illuminant D65 (Mitsuba's built-in `d65` spectrum). -->
    <shape type="rectangle" id="key_light">
        <transform name="to_world">
            <scale value="$key_half_m"/>
            <lookat origin="$key_x, $key_y, $key_z" target="$target_x, $target_y, $target_z" up="0, 1, 0"/>
        </transform>
        <emitter type="area" id="key_emitter">
            <texture type="d65" name="radiance" id="key_d65">
                <float name="scale" value="$key_scale"/>
            </texture>
        </emitter>
    </shape>

    <shape type="rectangle" id="fill_light">
        <transform name="to_world">
            <scale value="$fill_half_m"/>
            <lookat origin="$fill_x, $fill_y, $fill_z" target="$target_x, $target_y, $target_z" up="0, 1, 0"/>
        </transform>
        <emitter type="area" id="fill_emitter">
            <texture type="d65" name="radiance" id="fill_d65">
                <float name="scale" value="$fill_scale"/>
            </texture>
        </emitter>
    </shape>

    <emitter type="constant" id="ambient">
        <texture type="d65" name="radiance" id="ambient_d65">
            <float name="scale" value="$ambient_scale"/>
        </texture>
    </emitter>

    <!-- Skin where the skin mask is 1 (pulse-driven), the scan's own colour texture elsewhere. -->
    <bsdf type="blendbsdf" id="face">
        <texture type="bitmap" name="weight" id="skin_mask_tex">
            <string name="filename" value="$skin_mask_map"/>
            <boolean name="raw" value="true"/>
        </texture>
        <bsdf type="diffuse" id="face_other">
            <texture type="bitmap" name="reflectance" id="albedo_tex">
                <string name="filename" value="$texture"/>
            </texture>
        </bsdf>
        <bsdf type="skin" id="face_skin">
            <texture type="bitmap" name="melanin" id="melanin_tex">
                <string name="filename" value="$melanin_map"/>
                <boolean name="raw" value="true"/>
            </texture>
            <texture type="bitmap" name="blood" id="blood_tex">
                <string name="filename" value="$blood_map"/>
                <boolean name="raw" value="true"/>
            </texture>
            <texture type="bitmap" name="perfusion" id="perfusion_tex">
                <string name="filename" value="$perfusion_map"/>
                <boolean name="raw" value="true"/>
            </texture>
            <float name="so2" value="$so2"/>
            <float name="amplitude" value="$amplitude"/>
            <float name="roughness" value="$roughness"/>
            <float name="pulse" value="0"/>
        </bsdf>
    </bsdf>

    <shape type="ply" id="head">
        <string name="filename" value="$mesh"/>
        <ref id="face"/>
    </shape>
</scene>
