# yaml-language-server: $schema=vppsim.schema.json
#
# A reduced damper that runs the whole protocol (fill, pressurise, 5 drive cycles) in about two minutes on one
# core: a smaller, coarser envelope (n_kfc = 47, n_kfh = 25: about 800 foil spheres) and the paper's
# granules (a few hundred). Everything not written here is Table 1 / the defaults (see paper_table1.yaml).
name: quick
description: Reduced scene for smoke runs and tests, the whole protocol in about two minutes.

geometry:
  envelope_radius: 0.006       # [m]. Paper: 0.01
  envelope_height: 0.02        # [m]. Paper: 0.05
  foil_sphere_radius: 0.0004   # r_kf [m]. Paper: 0.00025. r_kg/r_kf = 2.5: at 2 granules squeeze through the net
  foil_thickness: 0.0008       # t_f = 2 r_kf, so Eq 1 holds

granules:
  radius: 0.001                # r_kg [m], Table 1

excitation:
  amplitude: 0.0004            # [m], 2 % of the height as in paper_table1 (1 mm of 50 mm)
  cycles: 5                    # paper: 15
