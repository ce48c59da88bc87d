# foldwing study file (docs/cli.md, "Studies"): the duke wing's flutter speed over
# fold angle and hinge stiffness, unsteady aerodynamics.
#   foldwing study run examples/duke_fold_hinge.yaml -o duke_fold_hinge
#   foldwing study plot duke_fold_hinge --x fold_angle_deg --y hinge_stiffness -o map.png
description: duke wing, fold angle x hinge stiffness
base:
  preset: duke                 # or  wing: my_wing.yaml  (relative to this file)
vary:
  fold_angle_deg: {start: 0, stop: 90, step: 10}       # deg, stop included: 10 values
  k: {start: 0.1, stop: 10.0, num: 7, log: true}       # N·m/rad, 7 values 0.1 ... 10
  aero: [unsteady]
compute:
  u_max: 60                    # m/s, highest airspeed searched
  n_modes: 4                   # still-air modes tracked
  sensitivities: [k, fold_angle_deg]   # dU_F/dk [m/s per N·m/rad], dU_F/dψ [m/s per deg]
  time_budget: 120             # s per point
