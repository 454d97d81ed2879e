// The paper's model (Renk 2011), analysis/model.py ported to GLSL: eq. (2) transmission,
// (6) light profile, (7) closed form (HAZE_METHOD 0, "exact") or (8) (1 "paper", 2 "simulator").
// Physical sign: dz(t) = (h - z_eye) - t sin(phi).

// The part [t0, t1] of the ray z(t) = eye_z + t s (0 <= t <= dist) inside 0 <= z <= h;
// returns false where the ray never enters the layer.
bool haze_interval(float eye_z, float s, float dist, out float t0, out float t1) {
    float h = haze_layer_top;
    bool inside = eye_z >= 0.0 && eye_z <= h;
    float t_lo, t_hi;
    if (s == 0.0) {
        t_lo = inside ? -haze_inf() : haze_inf();
        t_hi = inside ? haze_inf() : -haze_inf();
    } else {
        float ta = -eye_z / s, tb = (h - eye_z) / s;
        t_lo = min(ta, tb);
        t_hi = max(ta, tb);
    }
    t0 = max(t_lo, 0.0);
    t1 = min(t_hi, dist);
    return t1 > t0;
}

vec3 haze_direct(float surface_z, vec3 albedo, bool sky) {
    if (sky) return haze_sky_radiance;
    return albedo * haze_n0 * exp(-haze_delta * max(haze_layer_top - surface_z, 0.0));
}

vec3 haze_transmission(float len) {
#if HAZE_METHOD == 2
    vec3 t = min(HAZE_SIM_T_FACTOR * len / (HAZE_KOSCHMIEDER * haze_mfp), vec3(1.0e6));
    return exp(-t - t * t * t * t);
#else
    return isinf(len) ? vec3(0.0) : exp(-len / haze_mfp);
#endif
}

// The additive haze term of a ray that entered: (7) or (1 - T) N0 exp(ln(N_stray/N0)) of (8).
vec3 haze_stray(float len, float dz0, float dz_end, float s, vec3 t) {
#if HAZE_METHOD == 0
    vec3 inv_l = 1.0 / haze_mfp;
    vec3 k = inv_l - haze_delta * s;
    vec3 ak = abs(k);
    vec3 seg = isinf(len) ? 1.0 / ak : len * haze_relexp3(ak * len);
    vec3 expo = mix(-haze_delta * dz_end - len * inv_l, vec3(-haze_delta * dz0), greaterThanEqual(k, vec3(0.0)));
    return haze_n0 * exp(expo + log(seg) - log(haze_mfp));
#else
    vec3 dz = mix(vec3(dz_end), dz0 - s * haze_mfp, lessThan(haze_mfp, vec3(len)));
    return (1.0 - t) * haze_n0 * exp(-haze_delta * max(dz, vec3(0.0)));
#endif
}

// The pixel's linear colour; normal and sun_dir are not used by the paper's model.
vec3 haze_pixel(float eye_z, vec3 view_dir, float dist, vec3 albedo, vec3 normal, vec3 sun_dir) {
    bool sky = haze_is_sky(dist);
    float d = sky ? haze_inf() : dist;
    float s = clamp(view_dir.z, -1.0, 1.0);
    vec3 direct = haze_direct(eye_z + d * s, albedo, sky);
    float t0, t1;
    if (!haze_interval(eye_z, s, d, t0, t1)) return direct;
    float h = haze_layer_top;
    float len = t1 - t0;
    float dz0 = max(h - eye_z, 0.0);
    float dz_end = s == 0.0 ? dz0 : clamp(dz0 - s * len, 0.0, h);
    if (s > 0.0 && t1 < d) dz_end = 0.0;  // left through the top
    vec3 t = haze_transmission(len);
    return t * direct + haze_stray(len, dz0, dz_end, s, t);
}
