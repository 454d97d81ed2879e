// The haze's extinction profile in closed form (analysis/physics.py, analysis/segments.py),
// shared by the corrected methods' shaders. Uniforms: haze_layer_top, haze_box_top,
// haze_scale_height, haze_soft_scale, haze_soft_norm, haze_F_total; HAZE_PROFILE.

// Profile antiderivative F (F' = f, f(0) = 1) [m] enters only through haze_F_step below;
// HAZE_PROFILE 0 uniform, 1 exponential, 2 soft_top.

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

float haze_softplus(float x) { return max(x, 0.0) + haze_log1p(exp(-abs(x))); }

// F(z + dz) - F(z) without subtracting two values of F (z, z + dz inside the medium):
// numpy's ScenePhysics.antiderivative_step, the same branches.
float haze_F_step(float z, float dz) {
    float D = abs(dz);
    float sgn = dz < 0.0 ? -1.0 : 1.0;
#if HAZE_PROFILE == 0
    return sgn * D;
#else
    float z_lo = z + min(dz, 0.0);
#if HAZE_PROFILE == 1
    return sgn * exp(-z_lo * (1.0 / haze_scale_height)) * D * haze_relexp(D * (1.0 / haze_scale_height));
#else
    float a = (haze_layer_top - z_lo) * (1.0 / haze_soft_scale), d = D * (1.0 / haze_soft_scale);
    float b = a - d;
    float dm = min(d, 1.0);
    float small = haze_log1p(dm * haze_relexp(-dm) / (1.0 + exp(-b)));  // log1p(sigma(b) expm1(d))
    float diff = b > 0.0 ? d + haze_softplus(-a) - haze_softplus(-b) : haze_softplus(a) - haze_softplus(b);
    return sgn * haze_soft_norm * haze_soft_scale * (d < 1.0 ? small : diff);
#endif
#endif
}

// Relative optical depth x = tau(z) / tau(0) in [0, 1].
float haze_rel_depth(float z) {
    float zc = clamp(z, 0.0, haze_box_top);
    return haze_F_step(zc, haze_box_top - zc) / haze_F_total;
}

// Relative-depth step F(z_end) - F(z_eye) over F_total of the in-medium part of the segment
// from the eye (length dist, view cosine mu), without a difference of two large heights
// (numpy's analysis.segments.segment_depths): x_end = x_eye - step.
float haze_segment_step(float eye_z, float dist, float mu) {
    float z_a = clamp(eye_z, 0.0, haze_box_top);
    float dz = (eye_z >= 0.0 && eye_z <= haze_box_top) ? clamp(dist * mu, -z_a, haze_box_top - z_a)
                                                       : clamp(eye_z + dist * mu, 0.0, haze_box_top) - z_a;
    return haze_F_step(z_a, dz) / haze_F_total;
}
