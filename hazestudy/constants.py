"""Every default of the study, a named constant with its unit.

Scenes (through :mod:`hazestudy.scenes`), the haze plugin, the model and the report
draw on these, so a value is stated once. Lengths are metres, angles degrees,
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
#: at albedo 0.999 (STUDY.md); references must not be.
RR_DEPTH = 1000
#: Longest path (-1: unbounded; Russian roulette after RR_DEPTH ends paths).
MAX_DEPTH = -1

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

# --- Haze medium plugin (plugins/haze_medium.py) -------------------------------------
#: soft_top: the logistic scale is s = EDGE_WIDTH / SOFT_TOP_EDGE_SCALES, so the density
#: falls from 88 % to 12 % of its inner value across edge_width centred at top [1].
SOFT_TOP_EDGE_SCALES = 4.0
#: soft_top: the medium box is cut where the edge has fallen to this fraction [1].
SOFT_TOP_CUT = 1e-6
#: Number of plane waves in the deterministic noise [1].
NOISE_COMPONENTS = 6
#: Relative head-room on the segment majorant against float32 rounding [1].
MAJORANT_SAFETY = 1e-3

# --- Scenes (hazestudy/scenes.py, scenes/*.xml) ---------------------------------------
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

# --- Calibration (analysis/calibrate.py) ------------------------------------------
#: Priors. Log-uniform bounds of the mean free path lambda [m].
CAL_MFP_PRIOR_M = (0.1, 1.0e4)
#: Log-uniform bounds of the profile decay constant delta (6) [1/m].
CAL_DELTA_PRIOR_PER_M = (1.0e-5, 10.0)
#: Log-uniform bounds of the layer-top mean radiance N0 [radiance units].
CAL_N0_PRIOR = (1.0e-6, 1.0e3)
#: Uniform bounds of the Weber-Fechner parameter a (9) [1].
CAL_A_PRIOR = (0.0, 1.0)
#: Log-uniform bounds of the relative model-discrepancy scale s: likelihood variance
#: of a linear pixel = MC variance + (s * model)^2 [1].
CAL_DISCREPANCY_PRIOR = (1.0e-4, 1.0)
#: Stated scale of the perceptual residual: one CIELAB unit (dE*ab; a just-noticeable
#: difference is ~2.3) [CIELAB units].
CAL_PERCEPTUAL_SIGMA_DE = 1.0
#: Log-uniform bounds of the perceptual discrepancy t: perceptual variance per L*a*b*
#: component = CAL_PERCEPTUAL_SIGMA_DE^2 + t^2 [CIELAB units].
CAL_PERCEPTUAL_DISCREPANCY_PRIOR_DE = (1.0e-2, 100.0)
#: Most pixels per scene the likelihood uses (stratified subsample) [px].
CAL_MAX_PIXELS = 600
#: Convergence: run to at least this many integrated autocorrelation times [1].
CAL_N_TAU = 50
#: Burn-in steps (discarded) after starting around the MAP [steps].
CAL_BURN_STEPS = 300
#: Most production steps before giving up and flagging converged = false [steps].
CAL_MAX_STEPS = 4000
#: Autocorrelation check interval [steps].
CAL_CHECK_EVERY = 250
#: Fewest walkers (at least 2 * dimensions + 2 are used) [1].
CAL_MIN_WALKERS = 24
#: A parameter whose Laplace posterior sd exceeds this fraction of its prior sd is
#: not constrained by the data: it is fixed and reported as such [1].
CAL_UNCONSTRAINED_RATIO = 0.5
#: A posterior median closer to a prior bound than this fraction of the prior range
#: (in the sampled, log or linear, coordinate) is flagged as unconstrained [1].
CAL_PRIOR_BOUND_FRACTION = 0.02
#: Acceptance fractions outside this range are flagged [1].
CAL_ACCEPTANCE_RANGE = (0.1, 0.9)
#: Floor of the linear likelihood's variance, relative to the mean reference squared
#: (keeps noise-free pixels, e.g. clear sky, finite) [1].
CAL_VAR_FLOOR_REL = 1.0e-6
#: A dataset's three channels count as identical (a grey scene: one channel carries all
#: the information, the others are copies of it, noise included) when its mean and
#: variance images agree across channels to this relative tolerance (float32 renders
#: stored and combined in float64) [1].
CAL_GREY_RTOL = 1.0e-6
#: Two fitted parameters whose posterior correlation exceeds this in absolute value are
#: reported as a degenerate pair (``degenerate`` in the result) [1].
CAL_DEGENERATE_RHO = 0.95
