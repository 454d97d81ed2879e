// Full-screen pass that evaluates haze_pixel() per texel of the geometry textures
// (analysis/glsl/harness.glsl; used by the tests and the benchmark, and an example).
uniform sampler2D geo_dir_dist;    // xyz: unit view direction (z up), w: distance to the surface [m] (inf: sky)
uniform sampler2D geo_albedo_eye;  // xyz: Lambertian albedo of the surface, w: eye height [m]
uniform sampler2D geo_normal;      // xyz: unit surface normal (any side; 0 for sky)
uniform vec3 geo_sun_dir;          // unit vector toward the sun (z up)
out vec4 frag_colour;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec4 dd = texelFetch(geo_dir_dist, p, 0);
    vec4 ae = texelFetch(geo_albedo_eye, p, 0);
    vec3 n = texelFetch(geo_normal, p, 0).xyz;
    frag_colour = vec4(haze_pixel(ae.w, dd.xyz, dd.w, ae.xyz, n, geo_sun_dir), 1.0);
}
