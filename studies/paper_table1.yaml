# yaml-language-server: $schema=vppsim.schema.json
#
# The founding paper's damper: Chodkiewicz, Lengiewicz, Zalewski, "Discrete element method approach to
# modelling VPP dampers", Table 1, with 15 drive cycles (§3). SI units throughout.
# "Table 1" marks the paper's values; "CHOICE" marks values the paper leaves open and what we picked.
name: paper_table1
description: Table 1 of the founding paper, 15 drive cycles.

geometry:
  envelope_radius: 0.01        # s_r [m], Table 1
  envelope_height: 0.05        # s_h [m], Table 1
  foil_sphere_radius: 0.00025  # r_kf [m], Table 1
  foil_thickness: 0.0005       # t_f [m]. CHOICE: not given; 2 r_kf, the Eq 1 limit t_f >= 2 r_kf
  envelope: foil               # the paper's sphere-net envelope (Eqs 7-10)

foil:
  young_modulus: 100.0e6       # E_f [Pa], Table 1 (100 MPa)
  poisson_ratio: 0.25          # nu_f, Table 1 (Yade's k_s/k_n)
  density: 920.0               # [kg/m^3]. CHOICE: low-density polyethylene
  mass_rule: material          # CHOICE: sphere volume x density (not the foil's areal mass)
  friction_angle: 0.3          # [rad]. CHOICE: tan = 0.31
  compression_factor: 1.0      # alpha of Eq 6. CHOICE: off; Eq 1 holds, so no treatment is needed
  modulus_rule: paper          # E_kf by Eq 2
  bending_factor: 0.0          # alpha_r. CHOICE: no bending springs (the paper mentions none)

granules:
  radius: 0.001                # r_kg [m], Table 1
  radius_spread: 0.0           # CHOICE: monodisperse, as the paper's single r_kg
  young_modulus: 1.0e9         # E_k [Pa], Table 1 (1.0 GPa)
  poisson_ratio: 0.25          # nu_k, Table 1
  density: 1050.0              # [kg/m^3]. CHOICE: polystyrene-like
  friction_angle: 0.5          # [rad]. CHOICE: tan = 0.55
  count: fill                  # §3: granules fall in until no more can enter
  contact_law: linear          # Yade's Cundall-Strack law, as in the paper

loading:
  underpressure: 0.06e6        # p [Pa]. CHOICE: 0.06 MPa, mid-range of VPP experiments
  ramp_time: 0.01              # [s]. CHOICE
  hold_time: 0.01              # [s]. CHOICE: minimum hold before the drive
  hold_unbalanced_force: 1.0e-2  # CHOICE: equilibrium when the unbalanced force (Yade's) is below 1e-2
  hold_max_time: 0.05          # [s]. CHOICE; a hold that times out is a warning

excitation:
  amplitude: 0.001             # A [m]. CHOICE: 1 mm (2 % of s_h)
  frequency: 20.0              # f [Hz]. CHOICE: already a time scaling of ~1 Hz experiments
  cycles: 15                   # §3: 15 oscillations
  ramp_cycles: 1.0             # CHOICE: the amplitude ramps in over the first cycle (no velocity jump)
  waveform: sine
  driven_rows: 3               # §3: the top three rings are driven
  fixed_rows: 1                # §3: one bottom ring is fixed

stages:
  fill:
    quiet_time: 0.01           # [s]. CHOICE: full when no granule entered for this long
    kinetic_energy_per_granule: 1.0e-9  # [J]. CHOICE
    max_time: 0.5              # [s]. CHOICE: give up filling after this long
    gravity: 9.81              # [m/s^2]
    gravity_in_drive: true     # CHOICE: keep gravity after filling

numerics:
  time_step_safety: 0.3        # CHOICE: dt = 0.3 x critical step
  time_step: null              # derive it from the safety factor
  force_time_step: false
  local_damping:               # Yade's Cundall local damping per stage. CHOICE
    fill: 0.2
    pressurise: 0.2
    oscillate: 0.0             # off in the drive: the loop is friction's (README "Accuracy and cost")
  mass_scaling:                # inertia only; the weight stays physical. CHOICE: auto (vppsim show prints them)
    granules: auto             # largest S_g with the drive's inertial number <= inertial_number_max
    foil: auto                 # smallest S_f that lifts the foil's critical step to the granules'
  fill_mass_scaling:           # the fill's own: the packing does not depend on the drive's scaling. CHOICE
    granules: 1.0              # physical: with physical weight heavier granules would only fall slower
    foil: auto
  inertial_number_max: 1.0e-3  # quasi-static limit of the drive
  time_scaling: 1.0            # no extra protocol speed-up
  neighbour_skin: 0.8          # Verlet skin / r_min: a build every ~400 drive steps (0.2: every ~90)
  threads: 0                   # all cores
  seed: 1
  max_overlap_ratio: 0.25       # guard; the driven rings press outer granules to ~0.1 r_kf

output:
  sample_interval: null        # default: 200 samples per drive cycle
  snapshot_frames: 0

backend:
  name: numba
  options: {}
