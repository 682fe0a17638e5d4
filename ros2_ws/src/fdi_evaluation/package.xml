<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fdi_evaluation</name>
  <version>0.2.0</version>
  <description>Offline evaluation of the monitor: closed-loop runs, threshold calibration, design report, bag analysis, plots, simulated bags and fault-injection campaigns.</description>
  <maintainer email="sil-fdi@example.com">SIL FDI maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>sil_common</exec_depend>
  <exec_depend>building_sim</exec_depend>
  <exec_depend>lqr_controller</exec_depend>
  <exec_depend>uio_bank</exec_depend>
  <exec_depend>fdi_supervisor</exec_depend>
  <exec_depend>sil_bag</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- campaigns also need dask, distributed and pyarrow: pip-only here (requirements.txt) -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-psutil</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
