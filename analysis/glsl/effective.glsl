// The "effective" method (analysis/corrected/patchy.py, effective_radiance): twostream's
// light field of the mean slab, the view ray's transmittance the ensemble mean <exp(-tau)>
// of a gamma-distributed optical depth of mean t and variance CV^2 t^2 g(s / ell):
// exp(-t log1p(theta) / theta), theta = CV^2 t g. The path radiance int J (-dT/dt) dt is
// integrated exactly for T piecewise exponential between HAZE_EFF_SEGMENTS nodes at
// distances HAZE_EFF_FIRST min(ell, mfp) HAZE_EFF_RATIO^k. Uniforms haze_eff_cv, haze_eff_ell.

// g(x) = 2 (x - 1 + e^-x) / x^2 (series below HAZE_G_SERIES; 0 at inf).
float haze_path_g(float x) {
    if (x < HAZE_G_SERIES) {
        return 1.0 + x * (-1.0 / 3.0 + x * (1.0 / 12.0 + x * (-1.0 / 60.0 + x * (1.0 / 360.0 + x * (-1.0 / 2520.0
             + x * (1.0 / 20160.0 + x * (-1.0 / 181440.0 + x * (1.0 / 1814400.0))))))));
    }
    return isinf(x) ? 0.0 : 2.0 * (x - 1.0 + exp(-x)) / (x * x);
}

// log1p(y) / y for y >= 0 (series below HAZE_LOG1P_SERIES).
float haze_log1p_ratio(float y) {
    if (y < HAZE_LOG1P_SERIES) {
        return 1.0 + y * (-1.0 / 2.0 + y * (1.0 / 3.0 + y * (-1.0 / 4.0 + y * (1.0 / 5.0 + y * (-1.0 / 6.0
             + y * (1.0 / 7.0 - y / 8.0))))));
    }
    return log(1.0 + y) / y;
}
vec3 haze_log1p_ratio3(vec3 y) { return vec3(haze_log1p_ratio(y.r), haze_log1p_ratio(y.g), haze_log1p_ratio(y.b)); }

// -ln <exp(-tau)> over t mean slant optical depths and s metres (numpy's effective_depth).
vec3 haze_eff_depth(vec3 t, float s) {
    if (haze_eff_cv == 0.0 || haze_eff_ell == 0.0) return t;
    vec3 theta = haze_eff_cv * haze_eff_cv * t * haze_path_g(s * (1.0 / haze_eff_ell));
    bvec3 bad = bvec3(isinf(theta.r) || isnan(theta.r), isinf(theta.g) || isnan(theta.g), isinf(theta.b) || isnan(theta.b));
    return t * haze_log1p_ratio3(mix(theta, vec3(0.0), bad));
}

vec3 haze_pixel(float eye_z, vec3 view_dir, float dist, vec3 albedo, vec3 normal, vec3 sun_dir) {
    vec3 bg, L, tau_eye;
    haze_view_terms(eye_z, view_dir, dist, albedo, normal, sun_dir, bg, L, tau_eye);
    float mu = clamp(view_dir.z, -1.0, 1.0);
    float cos_sun = dot(view_dir, sun_dir);
    float z0, s0, seg;
    haze_medium_segment(eye_z, mu, dist, z0, s0, seg);
    vec3 local = vec3(haze_f(z0)) / haze_mfp;
    float lmax = max(local.r, max(local.g, local.b));
    float node = HAZE_EFF_FIRST * min(haze_eff_ell, lmax > 0.0 ? 1.0 / lmax : haze_inf());
    vec3 tail = haze_log1p_ratio3(2.0 * haze_eff_cv * haze_eff_cv * haze_eff_ell * local);
    vec3 t_a = vec3(0.0), e_a = vec3(0.0), path = vec3(0.0);
    for (int k = 0; k < HAZE_EFF_SEGMENTS; ++k) {
        float s_b = k < HAZE_EFF_SEGMENTS - 1 ? min(node, seg) : seg;
        vec3 t_b = k < HAZE_EFF_SEGMENTS - 1 ? min(haze_slant_depth(z0, mu, s_b), L) : L;
        node *= HAZE_EFF_RATIO;
        vec3 e_b = haze_eff_depth(t_b, s_b);
        vec3 span = t_b - t_a;
        bvec3 on = greaterThan(span, vec3(0.0));
        vec3 rate = mix(mix(vec3(1.0), (e_b - e_a) / mix(vec3(1.0), span, on), on), tail, isinf(t_b));
        vec3 piece = haze_path_radiance(tau_eye - mu * t_a, mu, cos_sun, span, rate);
        path += mix(vec3(0.0), exp(-e_a) * rate * piece, on);
        t_a = t_b;
        e_a = e_b;
    }
    return exp(-e_a) * bg + path;
}
