// The corrected "twostream" method (analysis/corrected/twostream.py): the slab's delta-Eddington
// two-stream field, the sun's exact single scattering (Henyey-Greenstein, unscaled beam)
// and its forward-peak light scattered once more, the path integral of
// their source along the ray in closed form. No tables; the solution's constants are the
// haze_ts_* uniforms (per channel).
//   pixel = T L_bg + sum over the three exponentials of the source of int J e^-t dt

// int_0^L exp(-a0 - b t) dt without overflow; L may be +inf where b > 0.
vec3 haze_path(vec3 a0, vec3 b, vec3 L) {
    bvec3 inf = isinf(L);
    vec3 seg = mix(L * haze_relexp3(abs(b) * L), 1.0 / abs(b), inf);
    return exp(-a0 - mix(min(b, 0.0) * L, vec3(0.0), inf)) * seg;
}

// Diffuse fluxes F_up, F_dn at physical optical depth tau.
void haze_fluxes(vec3 tau, out vec3 up, out vec3 dn) {
    vec3 ts = haze_ts_scale * tau;
    vec3 ea = exp(-haze_ts_k * ts), eb = exp(-haze_ts_k * (haze_ts_tau_scaled - ts)), es = exp(-ts / haze_ts_mu0);
    up = haze_ts_amp_top * haze_ts_gamma2 * ea + haze_ts_amp_bottom * (haze_ts_gamma1 + haze_ts_k) * eb
       + haze_ts_c_up * es;
    dn = haze_ts_amp_top * (haze_ts_gamma1 + haze_ts_k) * ea + haze_ts_amp_bottom * haze_ts_gamma2 * eb
       + haze_ts_c_dn * es;
}

// Irradiance on a plane of unit normal n at optical depth tau: scaled sun + Eddington diffuse.
vec3 haze_surface_irradiance(vec3 tau, vec3 n, vec3 sun_dir) {
    vec3 up, dn;
    haze_fluxes(tau, up, dn);
    vec3 direct = haze_sun_irradiance * exp(-haze_ts_scale * tau / haze_ts_mu0);
    return direct * max(dot(n, sun_dir), 0.0) + up * (1.0 - n.z) * 0.5 + dn * (1.0 + n.z) * 0.5;
}

// The light scattered toward the eye along the segment from optical depth tau_a, L slant
// optical depths long, view cosine mu, the view ray attenuated by exp(-rate t) (1 in this
// method; numpy's analysis.corrected.twostream.path_radiance).
vec3 haze_path_radiance(vec3 tau_a, float mu, float cos_sun, vec3 L, vec3 rate) {
    float g = haze_g;
    vec3 p = haze_albedo / (2.0 * HAZE_PI) * (1.0 - 1.5 * g * mu);
    vec3 q = haze_albedo / (2.0 * HAZE_PI) * (1.0 + 1.5 * g * mu);
    vec3 s = haze_ts_scale, k = haze_ts_k, g1 = haze_ts_gamma1, g2 = haze_ts_gamma2;
    float phase = (1.0 - g * g) / pow(1.0 + g * g - 2.0 * g * cos_sun, 1.5);
    // the sun (numpy's sun_terms): exact single scattering of the unscaled beam, and the
    // forward-peak light (scaled beam minus unscaled) scattered once more as if collimated
    vec3 a_ss = haze_albedo * (haze_sun_irradiance / (4.0 * HAZE_PI)) * phase;
    vec3 exact = haze_path(tau_a / haze_ts_mu0, rate - mu / haze_ts_mu0, L);
    vec3 scaled = haze_path(s * tau_a / haze_ts_mu0, rate - s * mu / haze_ts_mu0, L);
    vec3 single = a_ss * exact, peak = a_ss * (scaled - exact);
    vec3 a_sun = p * haze_ts_c_up + q * haze_ts_c_dn;
    vec3 a_top = haze_ts_amp_top * (p * g2 + q * (g1 + k));
    vec3 a_bot = haze_ts_amp_bottom * (p * (g1 + k) + q * g2);
    return single + peak + a_sun * scaled
         + a_top * haze_path(k * s * tau_a, rate - k * s * mu, L)
         + a_bot * haze_path(k * (haze_ts_tau_scaled - s * tau_a), rate + k * s * mu, L);
}

// The view ray's background bg (surface, sky above, ground below), the in-medium
// segment's slant optical depth L and the vertical optical depth tau_eye where it starts
// (numpy's analysis.corrected.twostream.view_terms).
void haze_view_terms(float eye_z, vec3 view_dir, float dist, vec3 albedo, vec3 normal, vec3 sun_dir,
                     out vec3 bg, out vec3 L, out vec3 tau_eye) {
    float mu = clamp(view_dir.z, -1.0, 1.0);
    float x_eye = haze_rel_depth(eye_z);
    bool sky = haze_is_sky(dist);
    bool inside = eye_z >= 0.0 && eye_z <= haze_box_top;
    float x_end, step;  // step: |relative depth| of the in-medium segment
    if (sky) {
        x_end = mu > 0.0 ? 0.0 : (mu < 0.0 ? 1.0 : x_eye);
        step = abs(x_end - x_eye);
        bg = mu >= 0.0 ? haze_sky_radiance
                       : haze_ground_albedo / HAZE_PI * haze_surface_irradiance(haze_tau_total, vec3(0.0, 0.0, 1.0), sun_dir);
    } else {
        float st = haze_segment_step(eye_z, dist, mu);
        x_end = clamp(x_eye - st, 0.0, 1.0);
        step = abs(st);
        vec3 n = dot(normal, view_dir) > 0.0 ? -normal : normal;  // the side facing the eye
        bg = albedo * (1.0 / HAZE_PI) * haze_surface_irradiance(x_end * haze_tau_total, n, sun_dir);
    }
    if (abs(mu) < HAZE_FLAT_MU) {
        vec3 local = vec3(haze_f(eye_z)) / haze_mfp;
        float d = sky ? (inside ? haze_inf() : 0.0) : dist;
        L = mix(local * d, vec3(0.0), lessThanEqual(local, vec3(0.0)));
    } else {
        L = step * haze_tau_total / abs(mu);
    }
    tau_eye = x_eye * haze_tau_total;
}
