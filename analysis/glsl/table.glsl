// The corrected "table" method (analysis/corrected.py): the scene slab's discrete-ordinates
// field from two small float tables (analysis/disort_table.py, same axes and the same
// trilinear texel-fetch interpolation as numpy's).
//   sky:     L = I(tau_eye, w)
//   surface: L = T albedo/pi E(tau_end, n) + I(tau_eye, w) - T I(tau_end, w)
// Textures (RGB32F, NEAREST; texel (i, j, k) = table[k, j, i] of the .npy files):
//   haze_radiance_table   width n_phi, height 2 n_mu, depth n_x   I [E per sr]
//   haze_irradiance_table width n_az,  height n_theta, depth n_xe  E [E]
uniform sampler3D haze_radiance_table;
uniform sampler3D haze_irradiance_table;

// Profile antiderivative F (F' = f, f(0) = 1) [m]; HAZE_PROFILE 0 uniform, 1 exponential, 2 soft_top.
float haze_F(float z) {
#if HAZE_PROFILE == 0
    return z;
#elif HAZE_PROFILE == 1
    return -haze_scale_height * exp(-z * (1.0 / haze_scale_height));
#else
    float x = (haze_layer_top - z) * (1.0 / haze_soft_scale);
    return -haze_soft_norm * haze_soft_scale * (max(x, 0.0) + haze_log1p(exp(-abs(x))));
#endif
}

// Extinction profile shape f(z) inside the medium [1].
float haze_f(float z) {
    if (z < 0.0 || z > haze_box_top) return 0.0;
#if HAZE_PROFILE == 0
    return 1.0;
#elif HAZE_PROFILE == 1
    return exp(-z * (1.0 / haze_scale_height));
#else
    return haze_soft_norm / (1.0 + exp(min((z - haze_layer_top) / haze_soft_scale, 80.0)));
#endif
}

// Relative optical depth x = tau(z) / tau(0) in [0, 1].
float haze_rel_depth(float z) {
    float top = haze_F(haze_box_top);
    return (top - haze_F(clamp(z, 0.0, haze_box_top))) / (top - haze_F(0.0));
}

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

// Trilinear fetch at fractional indices c (x: width axis, y: height, z: depth) inside the
// block of rows [row0, row0 + rows) (numpy's analysis.disort_table.trilinear).
vec3 haze_trilinear(sampler3D tab, vec3 c, int row0, int rows) {
    ivec3 size = textureSize(tab, 0);
    ivec3 n = ivec3(size.x, rows, size.z);
    vec3 cc = clamp(c, vec3(0.0), vec3(n - 1));
    ivec3 i = min(ivec3(floor(cc)), n - 2);
    vec3 f = cc - vec3(i);
    i.y += row0;
    vec3 r[2];
    for (int a = 0; a < 2; ++a) {
        vec3 lo = texelFetch(tab, ivec3(i.x, i.y, i.z + a), 0).rgb * (1.0 - f.x)
                + texelFetch(tab, ivec3(i.x + 1, i.y, i.z + a), 0).rgb * f.x;
        vec3 hi = texelFetch(tab, ivec3(i.x, i.y + 1, i.z + a), 0).rgb * (1.0 - f.x)
                + texelFetch(tab, ivec3(i.x + 1, i.y + 1, i.z + a), 0).rgb * f.x;
        r[a] = lo * (1.0 - f.y) + hi * f.y;
    }
    return r[0] * (1.0 - f.z) + r[1] * f.z;
}

float haze_depth_coord(float x, int n) {
    float xc = clamp(x, 0.0, 1.0);
    float half_angle = 2.0 * haze_asin(sqrt(min(xc, 1.0 - xc)));  // acos(1 - 2x), no cancellation
    return (xc <= 0.5 ? half_angle : HAZE_PI - half_angle) * (float(n - 1) / HAZE_PI);
}

// I(tau, w): relative depth x, view cosine mu, azimuth from the sun phi [rad].
vec3 haze_field(float x, float mu, float phi) {
    ivec3 size = textureSize(haze_radiance_table, 0);
    int n_mu = size.y / 2;
    float j = haze_asin(min(abs(mu), 1.0)) * (float(n_mu - 1) / (0.5 * HAZE_PI));
    vec3 c = vec3(phi * (float(size.x - 1) / HAZE_PI), j, haze_depth_coord(x, size.z));
    return haze_trilinear(haze_radiance_table, c, mu >= 0.0 ? n_mu : 0, n_mu);
}

// E(tau, n): relative depth x, normal z-component nz, normal azimuth from the sun naz [rad].
vec3 haze_irradiance(float x, float nz, float naz) {
    ivec3 size = textureSize(haze_irradiance_table, 0);
    float theta = haze_acos(clamp(nz, -1.0, 1.0));
    vec3 c = vec3(naz * (float(size.x - 1) / HAZE_PI), theta * (float(size.y - 1) / HAZE_PI),
                  haze_depth_coord(x, size.z));
    return haze_trilinear(haze_irradiance_table, c, 0, size.y);
}

vec3 haze_pixel(float eye_z, vec3 view_dir, float dist, vec3 albedo, vec3 normal, vec3 sun_dir) {
    vec2 sun_h = haze_sun_horizontal(sun_dir);
    float mu = clamp(view_dir.z, -1.0, 1.0);
    float phi = haze_folded_azimuth(view_dir.xy, sun_h);
    float x_eye = haze_rel_depth(eye_z);
    vec3 L = haze_field(x_eye, mu, phi);
    if (haze_is_sky(dist)) return L;
    vec3 n = dot(normal, view_dir) > 0.0 ? -normal : normal;  // the side facing the eye
    float z_end = max(eye_z + dist * mu, 0.0);
    float x_end = haze_rel_depth(z_end);
    vec3 tau = abs(mu) < HAZE_FLAT_MU ? haze_f(eye_z) / haze_mfp * dist
                                      : abs(x_eye - x_end) * haze_tau_total / abs(mu);
    vec3 T = exp(-tau);
    vec3 E = haze_irradiance(x_end, n.z, haze_folded_azimuth(n.xy, sun_h));
    return L + T * (albedo * (1.0 / HAZE_PI) * E - haze_field(x_end, mu, phi));
}
