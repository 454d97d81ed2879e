// The "column" method (analysis/corrected/patchy.py, column_radiance), the independent-column
// idea: the view ray's transmittance from the density it crosses (marched: the density at
// each step's midpoint times the profile's closed-form depth of the step), the light field
// twostream's mean slab at the optical depth of the vertical column above each point.
// Textures (R32F; texel (i, j, k) = table[k, j, i, 0] of the .npy files):
//   haze_density       the field d, placed by haze_field_origin / haze_field_size, the
//                      field's filter, REPEAT in x, y where it is periodic, CLAMP in z
//   haze_column_ratio  profile-weighted mean density of the column above, LINEAR, the same
//                      x-y placement, z placed by haze_column_z (origin, size) [m]
uniform sampler3D haze_density;
uniform sampler3D haze_column_ratio;

float haze_density_at(vec3 p) { return texture(haze_density, (p - haze_field_origin) / haze_field_size).r; }

// Vertical optical depth of the column above p (clamped to the mean slab's total).
vec3 haze_column_depth(vec3 p) {
    float z = clamp(p.z, 0.0, haze_box_top);
    vec3 tau1 = haze_rel_depth(z) * haze_tau_total / haze_mean_density;  // density 1
    vec3 c = vec3((p.xy - haze_field_origin.xy) / haze_field_size.xy, (z - haze_column_z.x) / haze_column_z.y);
    return min(texture(haze_column_ratio, c).r * tau1, haze_tau_total);
}

vec3 haze_pixel(float eye_z, vec3 view_dir, float dist, vec3 albedo, vec3 normal, vec3 sun_dir) {
    vec3 bg, L, tau_eye;
    haze_view_terms(eye_z, view_dir, dist, albedo, normal, sun_dir, bg, L, tau_eye);
    float mu = clamp(view_dir.z, -1.0, 1.0);
    float cos_sun = dot(view_dir, sun_dir);
    float z0, s0, seg;
    haze_medium_segment(eye_z, mu, dist, z0, s0, seg);
    float top = haze_box_top;
    vec3 eye = vec3(0.0, 0.0, eye_z);
    float marched = min(seg, haze_column_reach);
    float n = clamp(ceil(marched / haze_column_step), 1.0, float(HAZE_COLUMN_MAX_STEPS));
    float h = marched / n;
    vec3 path = vec3(0.0), depth = vec3(0.0), done = vec3(0.0);
    for (int i = 0; i < HAZE_COLUMN_MAX_STEPS; ++i) {
        if (float(i) >= n) break;
        float s_a = s0 + float(i) * h;
        float z_a = clamp(eye_z + s_a * mu, 0.0, top);
        vec3 pm = eye + (s_a + 0.5 * h) * view_dir;
        pm.z = clamp(pm.z, 0.0, top);
        vec3 dt1 = haze_slant_depth(z_a, mu, h) / haze_mean_density;  // density 1
        vec3 st = haze_density_at(pm) * dt1;
        path += exp(-depth) * haze_path_radiance(haze_column_depth(eye + s_a * view_dir), mu, cos_sun, st, vec3(1.0));
        depth += st;
        done += haze_mean_density * dt1;
    }
    vec3 rest = mix(max(L - done, vec3(0.0)), L, isinf(L));
    path += exp(-depth) * haze_path_radiance(haze_column_depth(eye + (s0 + marched) * view_dir), mu, cos_sun, rest,
                                             vec3(1.0));
    bool sky = haze_is_sky(dist);
    if ((!sky || mu < 0.0) && !isinf(seg)) {  // the background's light from the column above its point
        vec3 n_s = sky ? vec3(0.0, 0.0, 1.0) : normal;
        n_s = dot(n_s, view_dir) > 0.0 ? -n_s : n_s;
        vec3 a = sky ? haze_ground_albedo : albedo;
        bg = a * (1.0 / HAZE_PI) * haze_surface_irradiance(haze_column_depth(eye + (s0 + seg) * view_dir), n_s, sun_dir);
    }
    return mix(exp(-depth - rest) * bg, vec3(0.0), isinf(rest)) + path;
}
