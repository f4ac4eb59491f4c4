# Malformed studies, each run through `vppsim validate` (tests/cli/test_cli_malformed_specs.py).
#
# id:        test id
# study:     the YAML written to study.yaml (omit it to run on a file that does not exist)
# overrides: command line KEY.PATH=VALUE items
# where:     location the message must name (study.yaml:line:column, or the override)
# path:      dotted field path the message must name
# mentions:  further text the message must contain (the offending value, the rule, the advice)

- id: wrong_type_text_for_number
  study: |
    geometry:
      envelope_radius: abc
  where: "study.yaml:2:20"
  path: geometry.envelope_radius
  mentions: ["'abc'", "valid number", "Write a number"]

- id: quoted_number_is_text
  study: |
    loading:
      underpressure: "60000"
  where: "study.yaml:2:18"
  path: loading.underpressure
  mentions: ["'60000'", "valid number"]

- id: boolean_for_number
  study: |
    geometry:
      envelope_height: true
  where: "study.yaml:2:20"
  path: geometry.envelope_height
  mentions: ["= true", "valid number"]

- id: negative_granule_radius
  study: |
    granules:
      radius: -0.001
  where: "study.yaml:2:11"
  path: granules.radius
  mentions: ["-0.001", "greater than 0"]

- id: zero_foil_thickness
  study: |
    name: thin
    geometry:
      foil_thickness: 0
  where: "study.yaml:3:19"
  path: geometry.foil_thickness
  mentions: ["= 0:", "greater than 0"]

- id: poisson_ratio_above_one
  study: |
    foil:
      poisson_ratio: 1.5
  where: "study.yaml:2:18"
  path: foil.poisson_ratio
  mentions: ["1.5", "at most 1"]

- id: fractional_cycle_count
  study: |
    excitation:
      cycles: 2.5
  where: "study.yaml:2:11"
  path: excitation.cycles
  mentions: ["2.5", "whole number"]

- id: zero_cycles
  study: |
    excitation:
      cycles: 0
  where: "study.yaml:2:11"
  path: excitation.cycles
  mentions: ["at least 1"]

- id: not_a_number
  study: |
    loading:
      underpressure: .nan
  where: "study.yaml:2:18"
  path: loading.underpressure
  mentions: ["finite number"]

- id: unknown_key_suggests_closest
  study: |
    geometry:
      envelope_radius: 0.01
      envelope_radus: 0.02
  where: "study.yaml:3:3"
  path: geometry.envelope_radus
  mentions: ["not a field of section 'geometry'", "Did you mean 'envelope_radius'?"]

- id: unknown_section_suggests_closest
  study: |
    name: typo
    granuels:
      radius: 0.001
  where: "study.yaml:2:1"
  path: granuels
  mentions: ["Did you mean 'granules'?"]

- id: unknown_key_without_close_match
  study: |
    numerics:
      flux_capacitor: 1.21e9
  where: "study.yaml:2:3"
  path: numerics.flux_capacitor
  mentions: ["Remove it", "time_step_safety"]

- id: envelope_kind_not_allowed
  study: |
    geometry:
      envelope: glass
  where: "study.yaml:2:13"
  path: geometry.envelope
  mentions: ["'glass'", "'foil' or 'rigid'"]

- id: negative_granule_count
  study: |
    granules:
      count: -5
  where: "study.yaml:2:10"
  path: granules.count
  mentions: ["-5", "at least 1", "'none'"]

- id: section_is_a_number
  study: |
    foil: 5
  where: "study.yaml:1:7"
  path: foil
  mentions: ["must be a mapping", "young_modulus"]

- id: name_with_spaces
  study: |
    name: my study
  where: "study.yaml:1:7"
  path: name
  mentions: ["'my study'", "letters, digits"]

- id: granule_wider_than_envelope
  study: |
    granules:
      radius: 0.011
  where: "study.yaml:2:11"
  path: granules.radius
  mentions: ["does not fit", "inner diameter"]

- id: granule_passes_foil_net
  study: |
    geometry:
      foil_sphere_radius: 0.00025
    granules:
      radius: 0.0002
  where: "study.yaml:4:11"
  path: granules.radius
  mentions: ["holes of the foil net", "geometry.foil_sphere_radius (at study.yaml:2:23)"]

- id: smallest_granule_passes_foil_net
  study: |
    granules:
      radius: 0.0003
      radius_spread: 0.2
  where: "study.yaml:2:11"
  path: granules.radius
  mentions: ["0.00024 m", "with radius_spread 0.2", "granules.radius_spread (at study.yaml:3:18)"]

- id: eq1_violated_without_eq6
  study: |
    geometry:
      foil_sphere_radius: 0.00025
      foil_thickness: 0.0004
  where: "study.yaml:3:19"
  path: geometry.foil_thickness
  mentions: ["Eq 1", "foil.compression_factor below 1", "foil.compression_factor (default, not written)"]

- id: too_few_spheres_around
  study: |
    geometry:
      envelope_radius: 0.0005
    granules:
      count: none
  where: "study.yaml:2:20"
  path: geometry.envelope_radius
  mentions: ["n_kfc", "= 6 spheres", "at least 8"]

- id: too_few_rows
  study: |
    geometry:
      envelope_height: 0.003
    granules:
      count: none
  where: "study.yaml:2:20"
  path: geometry.envelope_height
  mentions: ["n_kfh", "= 6 rows"]

- id: no_free_row_left
  study: |
    excitation:
      driven_rows: 50
      fixed_rows: 48
  where: "study.yaml:2:16"
  path: excitation.driven_rows
  mentions: ["= 98", "n_kfh - 2 = 98", "excitation.fixed_rows (at study.yaml:3:15)"]

- id: hold_shorter_than_minimum
  study: |
    loading:
      hold_time: 0.02
      hold_max_time: 0.01
  where: "study.yaml:3:18"
  path: loading.hold_max_time
  mentions: ["shorter than the minimum hold"]

- id: sweep_field_misspelt
  study: |
    sweep:
      axes:
        - field: loading.underpresure
          values: [1.0e4, 2.0e4]
  where: "study.yaml:3:14"
  path: sweep.axes.0.field
  mentions: ["Did you mean 'underpressure'?"]

- id: sweep_field_names_a_section
  study: |
    sweep:
      axes:
        - field: geometry
          values: [1, 2]
  where: "study.yaml:3:14"
  path: sweep.axes.0.field
  mentions: ["single value", "whole section"]

- id: sweep_value_invalid_for_its_field
  study: |
    sweep:
      axes:
        - field: loading.underpressure
          values: [1.0e4, abc]
  where: "study.yaml:4:23"
  path: sweep.axes.0.values.1
  mentions: ["'abc'", "valid number"]

- id: sweep_axis_without_values
  study: |
    sweep:
      axes:
        - field: loading.underpressure
  where: "study.yaml:3:7"
  path: sweep.axes.0.values
  mentions: ["missing"]

- id: zip_axes_of_different_lengths
  study: |
    sweep:
      combine: zip
      axes:
        - field: loading.underpressure
          values: [1.0e4, 2.0e4]
        - field: excitation.amplitude
          values: [0.001]
  where: "study.yaml:2:12"
  path: sweep.combine
  mentions: ["different lengths"]

- id: broken_yaml_indentation
  study: |
    geometry:
      envelope_radius: 0.01
     envelope_height: 0.05
  where: "study.yaml:3:"
  path: ""
  mentions: ["not valid YAML", "indentation"]

- id: broken_yaml_unclosed_bracket
  study: |
    geometry: {envelope_radius: 0.01
    foil: {}
  where: "study.yaml:2:5"
  path: ""
  mentions: ["not valid YAML"]

- id: duplicate_key
  study: |
    granules:
      radius: 0.001
      radius: 0.002
  where: "study.yaml:3:3"
  path: ""
  mentions: ["duplicate key"]

- id: top_level_is_a_list
  study: |
    - geometry
    - foil
  where: "study.yaml:1:1"
  path: "<top level>"
  mentions: ["a list", "mapping of sections"]

- id: empty_file
  study: ""
  where: "study.yaml:1:1"
  path: "<top level>"
  mentions: ["empty"]

- id: missing_file
  where: "study.yaml"
  path: ""
  mentions: ["not found"]

- id: override_without_equals
  study: "name: fine\n"
  overrides: ["loading.underpressure"]
  where: "command line override #1 'loading.underpressure'"
  path: ""
  mentions: ["key.path=value"]

- id: override_unknown_path
  study: "name: fine\n"
  overrides: ["excitation.cycles=3", "loading.presure=1e4"]
  where: "command line override #2 'loading.presure=1e4'"
  path: loading.presure
  mentions: ["Did you mean 'underpressure'?"]

- id: override_wrong_type
  study: "name: fine\n"
  overrides: ["excitation.cycles=many"]
  where: "command line override #1 'excitation.cycles=many'"
  path: excitation.cycles
  mentions: ["'many'", "valid integer"]

- id: override_unparsable_value
  study: "name: fine\n"
  overrides: ["sweep.axes=[1,"]
  where: "command line override #1 'sweep.axes=[1,'"
  path: sweep.axes
  mentions: ["not valid YAML"]

- id: override_breaks_cross_field_rule
  study: |
    geometry:
      foil_thickness: 0.0005
  overrides: ["geometry.foil_thickness=1e-4"]
  where: "command line override #1 'geometry.foil_thickness=1e-4'"
  path: geometry.foil_thickness
  mentions: ["Eq 1", "0.0001"]

- id: override_below_a_value
  study: "name: fine\n"
  overrides: ["granules.radius.mean=0.001"]
  where: "command line override #1 'granules.radius.mean=0.001'"
  path: granules.radius
  mentions: ["single value"]

# Backend name and options: checked against the named backend's options model (vppsim.engine.options).
- id: unknown_backend
  study: |
    backend:
      name: yadee
  where: "study.yaml:2:9"
  path: backend.name
  mentions: ["'yadee'", "no backend", "'numba', 'yade'", "Did you mean 'yade'?"]

- id: unknown_backend_option_suggests_closest
  study: |
    backend:
      name: numba
      options:
        parallel_treshold: 100
  where: "study.yaml:4:5"
  path: backend.options.parallel_treshold
  mentions: ["not an option of backend 'numba'", "Did you mean 'parallel_threshold'?"]

- id: option_of_another_backend
  study: |
    backend:
      options: {threads: 2}
  where: "study.yaml:2:13"
  path: backend.options.threads
  mentions: ["not an option of backend 'numba'", "valid keys here: parallel_threshold"]

- id: backend_option_wrong_type
  study: |
    backend:
      options: {parallel_threshold: many}
  where: "study.yaml:2:33"
  path: backend.options.parallel_threshold
  mentions: ["'many'", "valid integer", "Write a whole number", "Default: 3000"]

- id: backend_option_out_of_range
  study: |
    backend:
      name: yade
      options:
        timeout: -5
  where: "study.yaml:4:14"
  path: backend.options.timeout
  mentions: ["-5", "greater than 0", "Seconds of wall time"]

- id: backend_options_not_a_mapping
  study: |
    backend:
      options: [parallel_threshold]
  where: "study.yaml:2:3"
  path: backend.options
  mentions: ["must be a mapping", "lines below 'options:'."]

- id: override_backend_option_wrong_type
  study: "name: fine\n"
  overrides: ["backend.options.parallel_threshold=2.5"]
  where: "command line override #1 'backend.options.parallel_threshold=2.5'"
  path: backend.options.parallel_threshold
  mentions: ["2.5", "valid integer"]

# Physically impossible requests.
- id: amplitude_beyond_half_the_free_height
  study: |
    geometry:
      envelope_radius: 0.006
      envelope_height: 0.02
      foil_sphere_radius: 0.0004
      foil_thickness: 0.0008
    excitation:
      amplitude: 0.0081
  where: "study.yaml:7:14"
  path: excitation.amplitude
  mentions: ["0.0081", "free height", "0.016 m", "below 0.008 m", "excitation.driven_rows (default, not written)"]

- id: hertz_mindlin_poisson_ratio_above_half
  study: |
    granules:
      contact_law: hertz-mindlin
      poisson_ratio: 0.6
  where: "study.yaml:3:18"
  path: granules.poisson_ratio
  mentions: ["0.6", "(-1, 0.5]", "granules.contact_law (at study.yaml:2:16)"]
