"""The study's physical, scene and rendering defaults, each a named constant with its unit.

A leaf module (it imports nothing): the plugins, the analysis library and the
application (:mod:`hazestudy.scenes`, the report) all draw on it, so a value is stated
once. Constants that belong to one piece of code live beside it instead (the haze
medium's numerics in :mod:`plugins.haze_medium`, the calibration's priors and sampler
settings in :mod:`analysis.calibration.settings`). Lengths are metres, angles degrees,
radiometric quantities in arbitrary but consistent units (sun irradiance in
"W m^-2", radiance in "W m^-2 sr^-1"; only ratios matter to the study).
"""

from __future__ import annotations

# --- Haze layer -------------------------------------------------------------------
#: Layer top height h above the ground [m].
LAYER_TOP_M = 100.0
#: Mean free path lambda = 1/sigma_t at the densest point of the profile [m].
MEAN_FREE_PATH_M = 10.0
#: Single-scattering albedo [1] (fog ~1.0, haze ~0.97, urban haze ~0.92).
ALBEDO = 0.99
#: Henyey-Greenstein asymmetry g [1] (fog ~0.85, haze ~0.7).
HG_G = 0.7
#: Density profile name: "uniform", "exponential" or "soft_top".
PROFILE = "uniform"
#: Scale height of the exponential profile [m].
SCALE_HEIGHT_M = 50.0
#: Width of the soft top edge (logistic fall-off) [m].
EDGE_WIDTH_M = 5.0
#: Relative amplitude of the deterministic 3-D noise (0 = smooth layer) [1].
NOISE_AMPLITUDE = 0.0
#: Feature size of the noise [m].
NOISE_SCALE_M = 20.0
#: Lateral half-width of the (quasi-infinite) layer, ground and scene [m].
LATERAL_EXTENT_M = 2000.0

# --- Chromatic haze (hazestudy/scenes/params.py: angstrom, visibility) ---------------
#: Angstrom exponent alpha of the extinction, sigma_t(wl) ~ wl^-alpha [1]: 0 is grey (fog,
#: droplets much larger than the wavelength), about 1 to 1.5 for haze; the default is grey.
ANGSTROM = 0.0
#: Effective wavelengths of the R, G, B channels [nm]: the dominant wavelengths of the
#: sRGB / Rec.709 primaries seen from the D65 white, as colour-science's
#: ``colour.dominant_wavelength`` gives them (CIE 1931 2-degree observer, 1 nm table;
#: tests/test_colour_haze.py recomputes them). A primary's dominant wavelength is the
#: monochromatic light that matches its hue, so a channel's extinction is taken there.
CHANNEL_WAVELENGTHS_NM = (611.0, 549.0, 464.0)
#: Reference wavelength [nm] at which ``mfp`` and ``visibility`` are given: 550 nm, the
#: wavelength at which meteorological visibility is conventionally stated (near the
#: 555 nm peak of photopic sensitivity), so ``mfp_c = mfp (wl_c / 550 nm)^alpha``.
REFERENCE_WAVELENGTH_NM = 550.0

# --- Lighting ---------------------------------------------------------------------
#: Sun elevation above the horizon [deg].
SUN_ELEVATION_DEG = 45.0
#: Sun azimuth, from +x towards +y [deg].
SUN_AZIMUTH_DEG = 0.0
#: Sun irradiance on a plane normal to it [W m^-2].
SUN_IRRADIANCE = 1.0
#: Uniform sky radiance [W m^-2 sr^-1].
SKY_RADIANCE = 0.05
#: Lambertian ground albedo [1].
GROUND_ALBEDO = 0.3
#: Lambertian albedo of the target panels [1].
TARGET_ALBEDO = 0.5

# --- Camera -----------------------------------------------------------------------
#: Camera height above ground [m] for scenes with the eye inside the haze.
EYE_INSIDE_Z_M = 20.0
#: Camera height above ground [m] for scenes with the eye above the haze.
EYE_ABOVE_Z_M = 150.0
#: Horizontal field of view [deg].
FOV_DEG = 60.0
#: Film size [px].
WIDTH_PX = 64
HEIGHT_PX = 64

# --- Rendering --------------------------------------------------------------------
#: Samples per pixel per pass.
SPP = 64
#: Independent passes (seeds) per render; their spread gives the variance image.
PASSES = 4
#: Base seed; pass k uses seed BASE_SEED + k.
BASE_SEED = 0
#: Russian roulette starts at this depth. Mitsuba's default (5) is ~10 % biased low
#: at albedo 0.999 (docs/PHYSICS.md); references must not be.
RR_DEPTH = 1000
#: Longest path (-1: unbounded; Russian roulette after RR_DEPTH ends paths).
MAX_DEPTH = -1
#: Dr.Jit threads of one path-traced render. The image depends on it (docs/PHYSICS.md 8.11:
#: a thread count whose blocks split a pixel's samples, 3 at 8x8 x 64 spp, changes the last
#: float32 bits with any integrator; the 1-thread denormal difference is removed by running
#: the calling thread in the workers' float mode), so it is fixed, recorded and part of the
#: render's digest. At 2 threads each render tried reproduced its bits, on any worker with
#: the same CPU vector width.
RENDER_THREADS = 2
#: Most Dr.Jit threads a render may be given [1].
MAX_RENDER_THREADS = 1024

# --- Model ------------------------------------------------------------------------
#: Weber-Fechner parameter the flight simulator hard-codes [1].
SIMULATOR_A = 0.1
#: Lower clamp of the simulator's Weber-Fechner factor [1].
SIMULATOR_WF_CLAMP = 0.2
#: Koschmieder constant: visibility V = KOSCHMIEDER / beta (2 % contrast) [1].
KOSCHMIEDER = 3.912
#: Factor in the simulator's transmission exp(-t - t^4), t = factor * d / V [1].
SIMULATOR_T_FACTOR = 1.25

# --- Floating point ---------------------------------------------------------------
#: Relative offset of a ray restarted beyond a surface: ~(1 + |p|) * RAY_EPSILON_REL
#: scene units of medium are skipped at each entry into a medium box (float32).
RAY_EPSILON_REL = 9e-5

# --- The soft-top profile (plugins/haze_medium.py, analysis/physics.py) -------------
#: soft_top: the logistic scale is s = EDGE_WIDTH / SOFT_TOP_EDGE_SCALES, so the density
#: falls from 88 % to 12 % of its inner value across edge_width centred at top [1].
SOFT_TOP_EDGE_SCALES = 4.0
#: soft_top: the medium box is cut where the edge has fallen to this fraction [1].
SOFT_TOP_CUT = 1e-6

# --- Scenes (hazestudy/scenes/, scenes/*.xml) ---------------------------------------
#: Target panel distances along the view, in units of the mean free path lambda [1].
TARGET_DISTANCES_MFP = (0.5, 1.0, 2.0, 4.0)
#: Rows of target panels (image bands at different elevations) [1].
TARGET_ROWS = 2
#: Columns of ground targets in the above_down scene [1].
TARGET_COLUMNS = 3
#: Fraction of a target cell's width/height left free on each side of its panel [1].
TARGET_MARGIN = 0.2
#: Height of the above_down ground targets above the ground [m]; far above the float32
#: ray-restart offset, far below a mean free path.
TARGET_LIFT_M = 0.05
#: View elevation phi [deg] per scene kind (positive looking up).
VIEW_ELEVATION_INSIDE_DEG = 0.0
VIEW_ELEVATION_INSIDE_UP_DEG = 45.0
VIEW_ELEVATION_ABOVE_DOWN_DEG = -90.0
VIEW_ELEVATION_ABOVE_DEG = 0.0
#: Probe depths below the layer top [m].
PROBE_DEPTHS_M = (2.0, 5.0, 10.0, 20.0, 40.0, 80.0)
#: The medium box reaches this far below the ground [m], so the ground lies inside the
#: box (a box face on the ground would be a coincident surface) [m].
GROUND_SKIRT_M = 1.0
#: Largest accepted film size per side [px].
MAX_FILM_PX = 8192
