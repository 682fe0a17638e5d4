# diagnostic_aggregator analyzers for the SIL building monitor (docs/watching.md).
#
# On a ROS 2 Jazzy install (apt install ros-jazzy-diagnostic-aggregator):
#   ros2 run diagnostic_aggregator aggregator_node --ros-args --params-file \
#     $(ros2 pkg prefix fdi_supervisor)/share/fdi_supervisor/config/diagnostic_aggregator.yaml
# then /diagnostics_agg holds the tree below (rqt_robot_monitor, Foxglove's Diagnostics
# panels on /diagnostics_agg) and /diagnostics_toplevel_state the building's worst level.
#
# Every status the nodes publish on /diagnostics is named '<node>: <component>' (REP-107)
# and matches exactly one analyzer (tests/test_diagnostic_aggregator.py). Matching uses
# `startswith` only: in diagnostic_aggregator of Jazzy (ros2-jazzy, generic_analyzer.cpp)
# the `expected` and `name` lists never reach match(), so a status named only there lands
# in "Other" and its group reports it Missing.
analyzers:                      # the aggregator node's name
  ros__parameters:
    path: SIL building          # root of the tree
    sensors:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Building sensors    # the supervisor's decision per velocity sensor
      startswith: ['supervisor: sensor_']
      timeout: 5.0
    dampers:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Dampers             # the supervisor's decision per damper (actuator)
      startswith: ['supervisor: actuator_']
      timeout: 5.0
    diagnosis:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Fault diagnosis     # summary (fdi), ground motion, model mismatch, J_i against Th_i
      startswith: ['supervisor: fdi', 'supervisor: ground_motion', 'supervisor: model_mismatch',
                   'supervisor: evaluation']
      timeout: 5.0
    monitor:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Monitor nodes       # the graph's own health: rates, stale inputs, lag, counters
      startswith: ['simulator: ', 'controller: ', 'uio_bank: ', 'uio_observer',
                   'supervisor: inputs', 'supervisor: intake', 'supervisor: lag']
      timeout: 5.0
    recorder:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Recorder            # gaps, bytes written, queue depth of the bag
      startswith: ['recorder: ']
      timeout: 5.0
