// Shared helpers of the exported haze shaders (analysis/glsl/common.glsl).
// Units: lengths in metres, radiance in the scene's units; z up, the ground at z = 0.

const float HAZE_PI = 3.14159265358979;
// A distance at or beyond this is "no surface" (the sky); +inf works too [m].
const float HAZE_SKY_DISTANCE = 1.0e30;
// |x| below this: relexp by its Taylor series (cancellation-free) [1].
const float HAZE_RELEXP_SERIES = 0.1;

float haze_inf() { return uintBitsToFloat(0x7F800000u); }

bool haze_is_sky(float dist) { return !(dist < HAZE_SKY_DISTANCE); }

// (1 - exp(-x)) / x, 1 at 0; accurate near 0 (no expm1 in GLSL).
float haze_relexp(float x) {
    if (abs(x) < HAZE_RELEXP_SERIES) {
        return 1.0 + x * (-1.0 / 2.0 + x * (1.0 / 6.0 + x * (-1.0 / 24.0 + x * (1.0 / 120.0
             + x * (-1.0 / 720.0 + x * (1.0 / 5040.0))))));
    }
    return (1.0 - exp(-x)) / x;
}
vec3 haze_relexp3(vec3 x) { return vec3(haze_relexp(x.r), haze_relexp(x.g), haze_relexp(x.b)); }

// log(1 + y) for y >= 0, accurate for small y (no log1p in GLSL).
float haze_log1p(float y) { return y < 1.0e-4 ? y * (1.0 - 0.5 * y) : log(1.0 + y); }

// asin and acos through atan: Mesa's llvmpipe's own are off by up to 4e-4 rad (measured),
// its atan by 2e-6; (1 - x)(1 + x) keeps 1 - x^2 accurate near |x| = 1.
float haze_asin(float x) { return atan(x, sqrt(max((1.0 - x) * (1.0 + x), 0.0))); }
float haze_acos(float x) { return atan(sqrt(max((1.0 - x) * (1.0 + x), 0.0)), x); }
