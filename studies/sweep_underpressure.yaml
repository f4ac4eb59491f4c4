# yaml-language-server: $schema=vppsim.schema.json
#
# The quick scene (see quick.yaml) at five underpressures, 0.01 to 0.09 MPa: how the loop grows with p.
name: sweep_underpressure
description: Quick-sized scene swept over the underpressure, 0.01 MPa to 0.09 MPa in 5 levels.

geometry:
  envelope_radius: 0.006
  envelope_height: 0.02
  foil_sphere_radius: 0.0004
  foil_thickness: 0.0008

granules:
  radius: 0.001

excitation:
  amplitude: 0.0004
  cycles: 5

sweep:
  combine: grid
  axes:
    - field: loading.underpressure   # p [Pa]
      values: [0.01e6, 0.03e6, 0.05e6, 0.07e6, 0.09e6]
