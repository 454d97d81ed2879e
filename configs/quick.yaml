# The default study: small renders, every report section supported, under 5 min on 2 cores
# (the run prints each stage's wall and CPU seconds; the full preset carries what this cannot afford).
# Scene parameters use the names of `hazestudy render --set` (see hazestudy/scenes/params.py);
# anything not given takes the scene's default (analysis/constants.py).
name: quick
description: >
  Default study: the four eye/object cases and the light-profile probe at the default
  layer (h = 100 m, lambda = 10 m, albedo 0.99, g 0.7), one-parameter sweeps for the
  failure atlas, and the stiff/extreme cases of the stability audit.
seed: 20111004            # base seed of every render and of the calibration
render:                   # the path-traced references of the study's scenes
  spp: 32                 # samples per pixel per pass
  passes: 8               # independent passes (seeds): variance image, error vs time
  width: 24
  height: 24
truth:                    # noise-free discrete-ordinates images of the plane-parallel scenes and sweeps
  width: 32               # 1024 px an image (full: more): the evaluation's model images, their
  height: 32              # CIEDE2000 and the discrete-ordinates solves scale with it
validation:               # slab R, T against adding-doubling (8 cases)
  spp: 2048              # 16 seeds: the standard error of heavy-tailed estimates needs many
  seeds: 16
grid3d:                   # 3-D haze against Mitsuba's C++ grid medium, per pixel: one case of the full study's 25
  spp: 64                 # (configs/full.yaml), one perturbation that must disagree, the flux balance and its
  passes: 8               # absorbing control; measured 23 CPU-s
  kinds: [inside]
  cases: [noise]
  perturbations: [haze_albedo]
  flux: {spp: 4096, passes: 8, control_albedo: 0.9}
patchy_atlas:             # patchy haze (hazestudy/stages/patchy_atlas.py): a uniform field, one lognormal (CV 1,
  kinds: [inside]         # ell = the transport mfp) and the Kolmogorov field, 8 x 8 px at 2 x 16 spp on the
  film: 8                 # inside view: the machinery, not a verdict (about 20 s, most of it the scoring)
  spp: 16
  passes: 2
  cvs: [1.0]
  lengths: {transport: {scale: transport_mfp, factor: 1.0}}
  realistic: {cv: 1.0, outer_scale_m: 200, period_m: 800, cells: 32}
  block_px: 4
  tolerance: 0.1          # as the full study's
  set: {target_rows: 0}   # no panels: the plane-parallel methods' error at CV 0 is then their own
  perturbation:           # the uniform field's reference by the perturbation estimator, checked against the
    spp: 16               # path tracer (6 passes each: the agreement test's least)
    passes: 6
    max_cv: 0
    check: {spp: 16, passes: 6}
panel_reference:          # converged references near the panels (hazestudy/stages/panel_reference.py): the
  scenes: [inside]        # inside view by the perturbation estimator at its discrete-ordinates film, checked
  spp: 32                 # against the path tracer's render: the machinery (about 30 s, most of it the
  passes: 6               # L0 tables)
  check: {spp: 256, passes: 6}
  near_px: 2
shader_cost:              # every method as GLSL on the headless OpenGL here: px/s, cost vs the paper's
  px: 256
  frames: 7
  repeats: 3
ship:                     # what to ship: the table blended between suns (nodes at centre -/+ spacing/2)
  centres_deg: [30]       # a coarse table (17 x 9 x 13 | 9 x 7 x 4 nodes: the full study ships the default)
  spacings_deg: [10, 20]
calibration:
  method: paper           # the model whose parameters are tuned (the shader's)
  max_pixels: 300         # per scene, deterministic stratified subsample (documented in analysis/calibration);
                          # 150 saved a third of the calibration's CPU but left above_down's chains unconverged
  max_steps: 2000         # most production steps per chain (an unconverged chain is flagged)
  misfit: neff             # correlated misfit: each term tempered by its effective sample size (analysis/calibration/correlation.py)
  holdout_blocks: 4        # held-out validation: k-fold over k x k spatial blocks per scene, leave-one-scene-out jointly, regime fits
  coverage_replicates: 50  # coverage check of the intervals under the study's own residual fields (binomial error ~7 % at 68 %)

coverage_kernels:         # the calibration's coverage check again with exponential-kernel misfits of these
  lengths_px: [3]         # correlation lengths (a mechanism unlike the likelihood's and the study's fields)
  replicates: 20          # per length (about 0.3 s each)

# The scenes that are calibrated and shown side by side.
scenes:
  inside:      {kind: inside}
  inside_up:   {kind: inside_up, set: {eye_z: 90}}   # one lambda below the top: the sky shows through
  above_down:  {kind: above_down}
  above:       {kind: above}
  probe:       {kind: probe, set: {width: 16, height: 4}}   # per depth: width x height pixels

# Failure atlas: one parameter varied at a time on a base scene (error vs parameter).
sweeps:
  optical_thickness:      # layer optical thickness h / lambda (h varied, lambda fixed)
    base: inside
    param: h
    values: [30, 100, 200]
  albedo:
    base: inside
    param: albedo
    values: [0.9, 0.97, 0.999]
  g:
    base: inside
    param: g
    values: [0.0, 0.85]
  sun_elevation:
    base: inside
    param: sun_elevation
    values: [10, 80]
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
    values: [5, 40]
  probe_albedo:           # light profile: exponential (absorbing) vs linear (albedo 1)
    base: probe
    param: albedo
    values: [0.9, 1.0]
  eye_height:             # eye height relative to the layer top (h = 100 m)
    base: inside_up
    param: eye_z
    values: [50, 80, 95, 99]

  angstrom:               # chromatic haze: Angstrom exponent of the extinction (0 grey; mfp given at 550 nm);
    base: inside          # its non-zero values are also the states of the colour stage (lambda per channel vs grey)
    param: angstrom
    values: [0, 1.3]

# Two-parameter maps of the model's error on discrete-ordinates references (cheap: no noise).
maps:
  size: {width: 24, height: 24}
  maps:
    thickness_albedo:     # layer optical thickness (h, lambda = 10 m) x single-scattering albedo,
      base: inside        # the eye at one depth below the top for every h (eye_z = h - 2 lambda)
      set: {eye_depth_mfp: 2}
      x: {param: h, values: [30, 100, 300]}
      y: {param: albedo, values: [0.9, 0.99, 0.999]}
    thickness_eye_depth:  # layer optical thickness x the eye's depth below the top in lambda (albedo 0.99);
      base: inside        # cells whose eye would sit below the ground are left out
      x: {param: h, values: [30, 100, 300]}
      y: {param: eye_depth_mfp, values: [0.5, 2, 8]}
    sun_position:         # view azimuth from the sun x sun elevation
      base: inside
      x: {param: sun_azimuth, values: [0, 90, 180]}
      y: {param: sun_elevation, values: [10, 45, 80]}

# Laws across haze states (issue 20): see configs/full.yaml; here few, small states (the table method,
# about 4 s a state to build, is scored in the full study only).
laws:
  states: 4               # per regime
  seed: 2011
  size: {width: 16, height: 16}
  max_pixels: 60          # per state (the MAP fits are most of the stage)
  folds: 2
  corrected: [twostream]

# The path tracer against the discrete-ordinates solution, per pixel, over the regimes
# (besides every study scene, which is checked too): one parameter at a time from the default.
agreement:
  render_settings: {spp: 32, passes: 12, width: 20, height: 20}
  cases:
    - {name: "panels of albedo 1 (control)", kind: inside, set: {target_albedo: 1}}
    - {name: "inside, with panels", kind: inside}             # the panels' effect: this view with its panels
    - {name: "inside, no panels", kind: inside, set: {target_rows: 0}}   # ... and without (same seeds)
    - {name: "default, horizon view", kind: inside_up, set: {view_elevation: 10}}
    - {name: "tau 100", kind: inside_up, set: {view_elevation: 10, h: 1000, eye_z: 900}}
    - {name: "albedo 0.9", kind: inside_up, set: {view_elevation: 10, albedo: 0.9}}
    - {name: "g 0.85, sun 10 deg", kind: inside_up, set: {view_elevation: 10, g: 0.85, sun_elevation: 10}}
    - {name: "looking away from the sun", kind: inside_up, set: {view_elevation: 10, sun_azimuth: 180}}
    - {name: "eye above, across", kind: above_down, set: {view_elevation: -30, target_rows: 1, target_columns: 1, sun_azimuth: 90}}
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
  render_settings: {spp: 16, passes: 2, width: 24, height: 24}
