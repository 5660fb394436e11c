<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>jackknife_ros</name>
  <version>0.1.0</version>
  <description>
    Jackknife warning for tractor-semitrailers: an Extended Kalman Filter hitch-angle observer with a
    hitch phase-plane warning, and the simulator that tests it (nonlinear truck plant, pneumatic air
    brakes, tractor 4s/4m and trailer 2s/2m ABS over a J1939-like CAN bus), MCAP recording and replay.
  </description>
  <maintainer email="maintainers@jackknife-ros.invalid">jackknife_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS runtime: every message package and interface the nodes import. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- Python runtime with rosdep keys. python3-msgpack: python-can's udp_multicast interface;
       zstandard and lz4: MCAP chunk compression; tqdm: the studies' progress bar; numba: the
       compiled plant, brake and observer kernels (optional: everything runs, slower, without). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <exec_depend>python3-msgpack</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-lz4</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-dask</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <!-- Runtime, pip only (no rosdep key on every platform; `pip install -r requirements.txt`):
       cantools (the DBC codec), mcap and mcap-ros2-support (bag reading and decoding), rosbags
       (bag encoding without rclpy). -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-xdist</test_depend>
  <test_depend>python3-sympy</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- Test only, pip: filterpy (a baseline EKF), pytest-benchmark. -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
