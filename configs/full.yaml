# The full sweep: larger renders and denser sweeps, sized for about 1-2 hours on 2 cores.
# Scene parameters use the names of `hazestudy render --set` (see hazestudy/scenes/params.py);
# anything not given takes the scene's default (analysis/constants.py).
name: full
description: >
  Full study: the four eye/object cases and the light-profile probe at the default
  layer (h = 100 m, lambda = 10 m, albedo 0.99, g 0.7), one-parameter sweeps for the
  failure atlas, and the stiff/extreme cases of the stability audit.
seed: 20111004            # base seed of every render and of the calibration
render:
  spp: 64                 # samples per pixel per pass
  passes: 12              # independent passes (seeds): variance image, error vs time
  width: 40
  height: 40
truth:                    # noise-free discrete-ordinates images of the plane-parallel scenes and sweeps
  width: 128
  height: 128
validation:               # slab R, T against adding-doubling (8 cases)
  spp: 16384             # 16 seeds: the standard error of heavy-tailed estimates needs many
  seeds: 16
grid3d:                   # 3-D haze against Mitsuba's C++ grid medium, per pixel (hazestudy/checks/suite3d.py;
  spp: 64                 # docs/PHYSICS.md 8.13): every kind x case at 64 spp x 8 passes a side, 16 x 16 px
  passes: 8               # (above 32 x 32, the probe 16 x 2); its CPU seconds per case are in the report (section 1)
  kinds: [inside, inside_up, above_down, above, probe]
  cases: [noise, noise_exponential, step, smooth_random, periodic]
  perturbations: [cpp_density, cpp_sun, haze_albedo]   # power: each scaled by 0.9 must disagree ...
  perturb_kinds: [inside]                               # ... on one kind, every case
  flux: {spp: 16384, passes: 8, control_albedo: 0.9}    # flux balance per face meter; the control absorbs
patchy_atlas:             # patchy haze (hazestudy/stages/patchy_atlas.py, docs/PHYSICS.md 14): CV 0 once, then
  kinds: [inside, above_down]  # lognormal fields of CV 0.3 / 0.6 / 1 at ell = 0.5 mfp, the transport mfp and
  film: 24                # the diffusion length 1/sigma_tr (~ h at the default layer), and the Kolmogorov
  spp: 64                 # field; 24 x 24 px at 4 x 64 spp on both views: the renders' CPU seconds and noise
  passes: 4               # are in the report (section patchy), with the cost of a converged reference
  cvs: [0.3, 0.6, 1.0]
  lengths:
    sub_mfp: {scale: mfp, factor: 0.5}
    transport: {scale: transport_mfp, factor: 1.0}
    diffusion: {scale: diffusion_length, factor: 1.0}
  realistic: {cv: 1.0, outer_scale_m: 200, period_m: 800, cells: 64}
  block_px: 6             # area means over 6 x 6 px blocks (their width in ell is in the table)
  tolerance: 0.1          # a verdict: holds within 10 % rms net of the reference's noise, or breaks
  set: {target_rows: 0}   # no panels or ground targets: what the methods miss at CV 0 is then theirs, not the panels'
  perturbation:           # up to CV 0.3 the reference is the perturbation estimator, checked per pixel against
    spp: 64               # the path tracer at 6 x 64 spp; above, the path tracer's (the estimator's majorant is
    passes: 8             # the field's maximum: `hazestudy bench perturbation` prints both engines' efficiency)
    max_cv: 0.35
    check: {spp: 64, passes: 6}
panel_reference:          # converged references near the panels (hazestudy/stages/panel_reference.py, PHYSICS 15):
  scenes: [inside, above_down]   # the scenes with panels or targets, by the perturbation estimator at their
  spp: 64                 # discrete-ordinates film (128 x 128), 12 x 64 spp; each checked per pixel against the
  passes: 12              # path tracer on the study's path-traced scene (40 x 40), both at 8 x 256 spp (few
  check: {spp: 256, passes: 8}   # samples a pass are skewed on the panels: their variance estimate is too low)
  near_px: 3              # "near the panels": sky and ground pixels within 3 px of a panel
shader_cost:              # every method as GLSL on the headless OpenGL here: px/s, cost vs the paper's
  px: 1024
  frames: 15
  repeats: 3
ship:                     # what to ship: the table blended between suns (nodes at centre -/+ spacing/2)
  centres_deg: [15, 45]   # a low and a high sun; 14 tables of the shipped resolution, about 4 s each
  spacings_deg: [5, 10, 20]
  resolution: {}          # the shipped table
calibration:
  method: paper           # the model whose parameters are tuned (the shader's)
  max_pixels: 1500         # per scene, deterministic stratified subsample (documented in analysis/calibration)
  misfit: neff             # correlated misfit: each term tempered by its effective sample size (analysis/calibration/correlation.py)
  holdout_blocks: 4        # held-out validation: k-fold over k x k spatial blocks per scene, leave-one-scene-out jointly, regime fits
  coverage_replicates: 240 # coverage check of the intervals under the study's own residual fields (binomial error ~3 % at 68 %)
  coverage_emcee_checks: 50 # of them also fitted in full by emcee: the coverage of the intervals the calibration ships (~6-8 s each, to 50 tau; binomial error ~7 % at 68 %)

coverage_kernels:         # the calibration's coverage check again with exponential-kernel misfits of these
  lengths_px: [3, 6]         # correlation lengths (a mechanism unlike the likelihood's and the study's fields)
  replicates: 100          # per length (about 0.3 s each)
  emcee_checks: 24         # of them also fitted by emcee: the shipped (recalibrated) intervals scored on a mechanism no level saw (~8 s each)

# The scenes that are calibrated and shown side by side.
scenes:
  inside:      {kind: inside}
  inside_up:   {kind: inside_up, set: {eye_z: 90}}   # one lambda below the top: the sky shows through
  above_down:  {kind: above_down}
  above:       {kind: above}
  probe:       {kind: probe, set: {width: 32, height: 8}}   # per depth: width x height pixels

# Failure atlas: one parameter varied at a time on a base scene (error vs parameter).
sweeps:
  optical_thickness:      # layer optical thickness h / lambda (h varied, lambda fixed)
    base: inside
    param: h
    values: [30, 60, 100, 200, 300]
  albedo:
    base: inside
    param: albedo
    values: [0.8, 0.9, 0.95, 0.97, 0.999]
  g:
    base: inside
    param: g
    values: [0.0, 0.3, 0.5, 0.85]
  sun_elevation:
    base: inside
    param: sun_elevation
    values: [5, 10, 20, 30, 60, 80]
  sun_azimuth:            # view azimuth from the sun: toward (0), across (90), away (180)
    base: inside
    param: sun_azimuth
    values: [0, 90, 180]
  profile:                # density profile at the eye (20 m, 8 lambda below the top): uniform (the base) vs exponential
    base: inside
    param: profile
    values: [uniform, exponential]
  soft_top:               # width of a soft layer top around h = 100 m, seen from 10 m below it (eye_z = 90):
    base: inside_up       # an image of a plane-parallel layer depends on its profile only through the optical
    param: edge_width     # depths of the eye and of what each ray ends on, so the edge must reach the eye to
    set: {profile: soft_top}  # matter; 5 m (the default) does not (the control), 40 m does
    values: [5, 20, 40, 80]
  probe_albedo:           # light profile: exponential (absorbing) vs linear (albedo 1)
    base: probe
    param: albedo
    values: [0.8, 0.9, 0.97, 0.999, 1.0]
  probe_g:
    base: probe
    param: g
    values: [0.0, 0.85]
  eye_height:             # eye height relative to the layer top (h = 100 m)
    base: inside_up
    param: eye_z
    values: [10, 30, 50, 70, 90, 99]

  angstrom:               # chromatic haze: Angstrom exponent of the extinction (0 grey; mfp given at 550 nm);
    base: inside          # its non-zero values are also the states of the colour stage (lambda per channel vs grey)
    param: angstrom
    values: [0, 0.5, 1, 1.5, 2]

# Two-parameter maps of the model's error on discrete-ordinates references (cheap: no noise).
maps:
  size: {width: 48, height: 48}
  maps:
    thickness_albedo:     # layer optical thickness (h, lambda = 10 m) x single-scattering albedo,
      base: inside        # the eye at one depth below the top for every h (eye_z = h - 2 lambda)
      set: {eye_depth_mfp: 2}
      x: {param: h, values: [30, 60, 100, 200, 300, 1000]}
      y: {param: albedo, values: [0.8, 0.9, 0.97, 0.99, 0.999]}
    thickness_eye_depth:  # layer optical thickness x the eye's depth below the top in lambda (albedo 0.99);
      base: inside        # cells whose eye would sit below the ground are left out
      x: {param: h, values: [30, 100, 300, 1000]}
      y: {param: eye_depth_mfp, values: [0.5, 1, 2, 4, 8, 16, 32]}
    sun_position:         # view azimuth from the sun x sun elevation
      base: inside
      x: {param: sun_azimuth, values: [0, 45, 90, 135, 180]}
      y: {param: sun_elevation, values: [5, 10, 20, 45, 60, 80]}

# Laws across haze states (issue 20): a scrambled Sobol design of haze states per regime (eye inside,
# eye above; the box and the views: hazestudy/study/plan.py LAWS_DESIGN, LAWS_VIEWS), each a panel-free
# discrete-ordinates image (exact, noise free), a MAP fit of the paper's model with its Fisher information,
# and the laws fitted across the states (analysis/laws/fit.py): results/laws.json.
laws:
  states: 16              # per regime
  seed: 2011              # of the design (regime inside: seed, above: seed + 1) and of the folds
  size: {width: 48, height: 48}
  max_pixels: 300         # per state (the calibration's stratified subsample)
  folds: 4                # k-fold over states: the held-out errors
  corrected: [table, twostream]   # the corrected methods scored per state (table: about 4 s a state)

# The path tracer against the discrete-ordinates solution, per pixel, over the regimes
# (besides every study scene, which is checked too): one parameter at a time from the default.
agreement:
  render_settings: {spp: 64, passes: 16, width: 24, height: 24}
  cases:
    - {name: "panels of albedo 1 (control)", kind: inside, set: {target_albedo: 1}}
    - {name: "inside, with panels", kind: inside}             # the panels' effect: this view with its panels
    - {name: "inside, no panels", kind: inside, set: {target_rows: 0}}   # ... and without (same seeds)
    - {name: "above_down, with panels", kind: above_down}     # the ground targets seen from above: with ...
    - {name: "above_down, no panels", kind: above_down, set: {target_rows: 0}}   # ... and without (same seeds)
    - {name: "default, horizon view", kind: inside_up, set: {view_elevation: 10}}
    - {name: "tau 100", kind: inside_up, set: {view_elevation: 10, h: 1000, eye_z: 900}}
    - {name: "tau 100, albedo 0.999", kind: inside_up, set: {view_elevation: 10, h: 1000, eye_z: 900, albedo: 0.999}}
    - {name: "albedo 0.9", kind: inside_up, set: {view_elevation: 10, albedo: 0.9}}
    - {name: "albedo 0.999", kind: inside_up, set: {view_elevation: 10, albedo: 0.999}}
    - {name: "g 0", kind: inside_up, set: {view_elevation: 10, g: 0.0}}
    - {name: "g 0.85", kind: inside_up, set: {view_elevation: 10, g: 0.85}}
    - {name: "sun 10 deg", kind: inside_up, set: {view_elevation: 10, sun_elevation: 10}}
    - {name: "sun 80 deg", kind: inside_up, set: {view_elevation: 10, sun_elevation: 80}}
    - {name: "looking across the sun", kind: inside_up, set: {view_elevation: 10, sun_azimuth: 90}}
    - {name: "looking away from the sun", kind: inside_up, set: {view_elevation: 10, sun_azimuth: 180}}
    - {name: "eye above, toward", kind: above_down, set: {view_elevation: -30, target_rows: 1, target_columns: 1}}
    - {name: "eye above, away, sun 10 deg", kind: above_down, set: {view_elevation: -30, target_rows: 1, target_columns: 1, sun_azimuth: 180, sun_elevation: 10}}
    - {name: "chromatic haze, Angstrom 1.3, visibility 39 m", kind: inside, set: {angstrom: 1.3, visibility: 39, target_rows: 0}}   # per channel: hazestudy/stages/colour.py

# Stability audit: stiff and extreme cases for the renderer, the model and the fit.
stability:
  render:
    - {name: "optical thickness 1000", kind: inside, set: {h: 1000, mfp: 1, eye_z: 990}}
    - {name: "albedo exactly 1", kind: inside, set: {albedo: 1.0}}
    - {name: "albedo exactly 0", kind: inside_up, set: {albedo: 0.0, view_elevation: 10}}   # panel-free: its discrete-ordinates twin decides
    - {name: "grazing sun (1 deg)", kind: inside, set: {sun_elevation: 1}}
    - {name: "eye exactly at the layer top, looking at the horizon", kind: inside_up, set: {eye_z: 100, view_elevation: 1}}   # half the view looks down into the layer from tau = 0
    - {name: "looking straight up (phi = 90 deg)", kind: inside_up, set: {view_elevation: 90}}
  render_settings: {spp: 32, passes: 4, width: 32, height: 32}
