# The full sweep: larger renders and denser sweeps, sized for about 1-2 hours on 2 cores.
# Scene parameters use the names of `hazestudy render --set` (see hazestudy/scenes.py);
# anything not given takes the scene's default (hazestudy/constants.py).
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
validation:               # slab R, T against adding-doubling (8 cases)
  spp: 16384             # 16 seeds: the standard error of heavy-tailed estimates needs many
  seeds: 16
calibration:
  method: paper           # the model whose parameters are tuned (the shader's)
  max_pixels: 1500         # per scene, deterministic stratified subsample (documented in calibrate.py)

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
  profile:
    base: inside
    param: profile
    values: [exponential, soft_top]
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

# Stability audit: stiff and extreme cases for the renderer, the model and the fit.
stability:
  render:
    - {name: "optical thickness 1000", kind: inside, set: {h: 1000, mfp: 1, eye_z: 990}}
    - {name: "albedo exactly 1", kind: inside, set: {albedo: 1.0}}
    - {name: "albedo exactly 0", kind: inside, set: {albedo: 0.0}}
    - {name: "grazing sun (1 deg)", kind: inside, set: {sun_elevation: 1}}
    - {name: "eye exactly at the layer top", kind: inside_up, set: {eye_z: 100}}
    - {name: "looking straight up (phi = 90 deg)", kind: inside_up, set: {view_elevation: 90}}
  render_settings: {spp: 32, passes: 4, width: 32, height: 32}
