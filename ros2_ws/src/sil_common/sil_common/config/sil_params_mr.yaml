# The semi-active building: an MR damper per story, clipped-optimal control, load cells
# (docs/mr_damper.md, docs/interfaces.md). Only what differs from sil_params.yaml: every
# other key takes the shipped defaults, for the nodes (sil_common.ros.node_parameters) and
# offline (sil_common.parameters.load_parameters) alike.
#   python scripts/run_sil.py --params <this file>
/**:
  ros__parameters:
    building:
      actuator: mr                   # the command is each damper's voltage (V)
    controller:
      kind: clipped_optimal          # or passive_off (0 V), passive_on (V_max)
    simulator:
      scenario: elcentro_mr_driver_failure   # MR-only fault: damper 2's driver fails at 5 s
