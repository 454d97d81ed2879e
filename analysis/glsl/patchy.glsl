// Shared by the patchy-haze methods' shaders (analysis/corrected/patchy.py): the in-medium
// segment of a view ray and its slant optical depth in the mean field (profile in closed form).

// Where the ray's in-medium segment starts (height z0 [m], distance s0 from the eye [m]) and
// its length [m] (inf: horizontal sky ray inside; 0: no medium): numpy's medium_segment.
void haze_medium_segment(float eye_z, float mu, float dist, out float z0, out float s0, out float len) {
    float top = haze_box_top;
    bool level = abs(mu) < HAZE_FLAT_MU;
    float d = haze_is_sky(dist) ? haze_inf() : dist;
    s0 = 0.0;
    if (eye_z >= 0.0 && eye_z <= top) {
        z0 = eye_z;
        float ex = level ? haze_inf() : (mu > 0.0 ? (top - eye_z) / mu : eye_z / -mu);
        len = min(ex, max(d, 0.0));
    } else {
        z0 = top;
        if (!(mu < 0.0 && !level)) { len = 0.0; return; }
        s0 = (eye_z - top) / -mu;
        len = min(top / -mu, max(d - s0, 0.0));
    }
}

// Slant optical depth of the mean field from height z0 over s [m] along view cosine mu
// (numpy's slant_depth): local extinction x length below HAZE_FLAT_MU.
vec3 haze_slant_depth(float z0, float mu, float s) {
    if (abs(mu) < HAZE_FLAT_MU) {
        vec3 local = vec3(haze_f(z0)) / haze_mfp;
        return mix(local * s, vec3(0.0), lessThanEqual(local, vec3(0.0)));
    }
    float dz = clamp(isinf(s) ? sign(mu) * haze_inf() : s * mu, -z0, haze_box_top - z0);
    return vec3(abs(haze_F_step(z0, dz))) / haze_mfp / abs(mu);
}
