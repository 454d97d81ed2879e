// The corrected "table" method (analysis/corrected.py): the scene slab's discrete-ordinates
// field from two small float tables (analysis/disort_table.py, same axes; trilinear
// interpolation by the texture unit, which numpy's analysis.disort_table.trilinear mirrors).
//   sky:     L = I(tau_eye, w)
//   surface: L = T albedo/pi E(tau_end, n) + I(tau_eye, w) - T I(tau_end, w)
// Textures (RGBA32F, LINEAR, CLAMP_TO_EDGE; texel (i, j, k) = table[k, j, i] of the .npy
// files, alpha unused):
//   haze_radiance_table   width n_phi, height 2 n_mu + 2, depth n_x   I [E per sr]
//                         (rows: looking down, 2 guard rows, looking up)
//   haze_irradiance_table width n_az,  height n_theta, depth n_xe  E [E]
uniform sampler3D haze_radiance_table;
uniform sampler3D haze_irradiance_table;

// Azimuth in [0, pi] between the horizontal part of v and the sun's (0 where v is vertical).
float haze_folded_azimuth(vec2 v, vec2 sun_h) {
    float d = v.x * sun_h.x + v.y * sun_h.y;
    float c = abs(v.x * sun_h.y - v.y * sun_h.x);
    return (abs(d) + c) == 0.0 ? 0.0 : atan(c, d);
}

vec2 haze_sun_horizontal(vec3 sun_dir) {
    float r = length(sun_dir.xy);
    return r == 0.0 ? vec2(1.0, 0.0) : sun_dir.xy / r;
}

// Trilinear lookup at fractional node indices c (x: width axis, y: height, z: depth) by
// the texture unit's own filtering (RGBA32F, LINEAR, CLAMP_TO_EDGE): texel centres sit at
// (i + 0.5) / size, so index c maps to (c + 0.5) / size; the clamp to the edge nodes is
// the sampler's. One filtered fetch instead of eight texel fetches.
vec3 haze_lookup(sampler3D tab, vec3 c) {
    return texture(tab, (c + 0.5) / vec3(textureSize(tab, 0))).rgb;
}

float haze_depth_coord(float x, int n) {
    float xc = clamp(x, 0.0, 1.0);
    float half_angle = 2.0 * haze_asin(sqrt(min(xc, 1.0 - xc)));  // acos(1 - 2x), no cancellation
    return (xc <= 0.5 ? half_angle : HAZE_PI - half_angle) * (float(n - 1) / HAZE_PI);
}

// Width and height coordinates of the radiance table for view cosine mu and azimuth from
// the sun phi [rad]: the row inside its hemisphere's block (clamped to it), plus the
// block's first row (0 looking down, n_mu + 2 looking up: two guard rows between the
// blocks repeat their edge rows, so the filter never mixes the hemispheres).
vec2 haze_view_coord(float mu, float phi) {
    ivec3 size = textureSize(haze_radiance_table, 0);
    int n_mu = (size.y - 2) / 2;
    float j = haze_asin(min(abs(mu), 1.0)) * (float(n_mu - 1) / (0.5 * HAZE_PI));
    return vec2(phi * (float(size.x - 1) / HAZE_PI), min(j, float(n_mu - 1)) + (mu >= 0.0 ? float(n_mu + 2) : 0.0));
}

// I(tau, w) at relative depth x, view coordinates vc (haze_view_coord).
vec3 haze_field(float x, vec2 vc) {
    return haze_lookup(haze_radiance_table, vec3(vc, haze_depth_coord(x, textureSize(haze_radiance_table, 0).z)));
}

// E(tau, n): relative depth x, normal z-component nz, normal azimuth from the sun naz [rad].
vec3 haze_irradiance(float x, float nz, float naz) {
    ivec3 size = textureSize(haze_irradiance_table, 0);
    float theta = haze_acos(clamp(nz, -1.0, 1.0));
    vec3 c = vec3(naz * (float(size.x - 1) / HAZE_PI), theta * (float(size.y - 1) / HAZE_PI),
                  haze_depth_coord(x, size.z));
    return haze_lookup(haze_irradiance_table, c);
}

vec3 haze_pixel(float eye_z, vec3 view_dir, float dist, vec3 albedo, vec3 normal, vec3 sun_dir) {
    vec2 sun_h = haze_sun_horizontal(sun_dir);
    float mu = clamp(view_dir.z, -1.0, 1.0);
    vec2 vc = haze_view_coord(mu, haze_folded_azimuth(view_dir.xy, sun_h));
    float x_eye = haze_rel_depth(eye_z);
    vec3 L = haze_field(x_eye, vc);
    if (haze_is_sky(dist)) return L;
    vec3 n = dot(normal, view_dir) > 0.0 ? -normal : normal;  // the side facing the eye
    float step = haze_segment_step(eye_z, dist, mu);
    float x_end = clamp(x_eye - step, 0.0, 1.0);
    vec3 tau = abs(mu) < HAZE_FLAT_MU ? haze_f(eye_z) / haze_mfp * dist : abs(step) * haze_tau_total / abs(mu);
    vec3 T = exp(-tau);
    vec3 E = haze_irradiance(x_end, n.z, haze_folded_azimuth(n.xy, sun_h));
    return L + T * (albedo * (1.0 / HAZE_PI) * E - haze_field(x_end, vc));
}
