<?xml version="1.0" encoding="utf-8"?>
<!-- Light-profile probe: film rows measure the mean radiance N(z) at depths in the layer.
     Parameters are resolved and validated by hazestudy/scenes/ (kind "probe");
     the defaults below only make the file loadable on its own. Units: metres, 1/m. -->
<scene version="3.0.0">
    <default name="hazestudy_kind" value="probe"/>
    <default name="spp" value="16"/>
    <default name="integrator" value="volpath"/>
    <default name="max_depth" value="-1"/>
    <default name="rr_depth" value="1000"/>
    <default name="width" value="64"/>
    <default name="height" value="6"/>
    <default name="sigma_t" value="0.1, 0.1, 0.1"/>
    <default name="albedo" value="0.99, 0.99, 0.99"/>
    <default name="g" value="0.7"/>
    <default name="bottom" value="0"/>
    <default name="top" value="100"/>
    <default name="extent" value="2000"/>
    <default name="profile" value="uniform"/>
    <default name="scale_height" value="50"/>
    <default name="edge_width" value="5"/>
    <default name="noise_amplitude" value="0"/>
    <default name="noise_scale" value="20"/>
    <default name="noise_seed" value="0"/>
    <default name="density_file" value=""/>
    <default name="density_period" value=""/>
    <default name="density_filter" value="linear"/>
    <default name="box_center" value="0, 0, 49.5"/>
    <default name="box_half" value="2000, 2000, 50.5"/>
    <default name="sun_direction" value="-0.70710678, 0, -0.70710678"/>
    <default name="sun_irradiance" value="1"/>
    <default name="sky_radiance" value="0.05, 0.05, 0.05"/>
    <default name="ground_albedo" value="0.3, 0.3, 0.3"/>
    <default name="z_values" value="98, 95, 90, 80, 60, 20"/>
    <!-- The integrator: volpath (reference) or haze (plugins/haze_integrator.py), picked by
         SceneSpec.load(integrator=...) (hazestudy/scenes/integrators.py). -->
    <integrator type="$integrator">
        <integer name="max_depth" value="$max_depth"/>
        <integer name="rr_depth" value="$rr_depth"/>
    </integrator>

    <!-- The haze: one null-BSDF box whose interior is the hazeslab medium. Its bottom
         face lies GROUND_SKIRT_M below the ground, so the ground is inside the medium. -->
    <medium type="hazeslab" id="haze">
        <rgb name="sigma_t" value="$sigma_t"/>
        <rgb name="albedo" value="$albedo"/>
        <float name="bottom" value="$bottom"/>
        <float name="top" value="$top"/>
        <float name="extent" value="$extent"/>
        <string name="profile" value="$profile"/>
        <float name="scale_height" value="$scale_height"/>
        <float name="edge_width" value="$edge_width"/>
        <float name="noise_amplitude" value="$noise_amplitude"/>
        <float name="noise_scale" value="$noise_scale"/>
        <integer name="noise_seed" value="$noise_seed"/>
        <string name="density_file" value="$density_file"/>
        <string name="density_period" value="$density_period"/>
        <string name="density_filter" value="$density_filter"/>
        <phase type="hg">
            <float name="g" value="$g"/>
        </phase>
    </medium>
    <shape type="cube" id="haze_box">
        <transform name="to_world">
            <scale value="$box_half"/>
            <translate value="$box_center"/>
        </transform>
        <bsdf type="null"/>
        <ref name="interior" id="haze"/>
    </shape>

    <!-- Lambertian ground at z = 0, as wide as the layer. -->
    <shape type="rectangle" id="ground">
        <transform name="to_world">
            <scale x="$extent" y="$extent"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="$ground_albedo"/>
        </bsdf>
    </shape>

    <emitter type="directional" id="sun">
        <vector name="direction" value="$sun_direction"/>
        <rgb name="irradiance" value="$sun_irradiance, $sun_irradiance, $sun_irradiance"/>
    </emitter>
    <emitter type="constant" id="sky">
        <rgb name="radiance" value="$sky_radiance"/>
    </emitter>

    <!-- Film row i: mean radiance at (0, 0, z_i), directions uniform over the sphere
         (plugins/probe_sensor.py). The direct sun is not in the image (delta light). -->
    <sensor type="probe" id="probe">
        <string name="z_values" value="$z_values"/>
        <ref name="medium" id="haze"/>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$width"/>
            <integer name="height" value="$height"/>
            <string name="pixel_format" value="rgb"/>
            <rfilter type="box"/>
        </film>
    </sensor>
</scene>
