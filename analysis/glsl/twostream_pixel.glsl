// The "twostream" method's pixel (analysis/corrected/twostream.py, twostream_radiance):
// pixel = T L_bg + int J e^-t dt over the in-medium segment, both in closed form.

vec3 haze_pixel(float eye_z, vec3 view_dir, float dist, vec3 albedo, vec3 normal, vec3 sun_dir) {
    vec3 bg, L, tau_eye;
    haze_view_terms(eye_z, view_dir, dist, albedo, normal, sun_dir, bg, L, tau_eye);
    float mu = clamp(view_dir.z, -1.0, 1.0);
    return exp(-L) * bg + haze_path_radiance(tau_eye, mu, dot(view_dir, sun_dir), L, vec3(1.0));
}
