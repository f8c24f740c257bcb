"""ROS 2 robots over DDS, without a ROS installation (Cyclone DDS's Python binding).

- `msgs`: the standard messages as DDS types with ROS 2's type names (plain CDR, XCDR1);
- `codec`: pure bytes <-> messages <-> the project's types, and the checks on what arrives;
- `names`: topic names and namespaces, the domain id, ROS 2's QoS profiles;
- `participant`: one DDS participant shared by the devices, its receive thread, the probe;
- `driver`: `Ros2ScanSource` (/scan) and `Ros2Base` (/odom in, /cmd_vel out) for the loop;
- `state`, `publisher`: the console's state for RViz2 / Foxglove under /semg/ and /diagnostics;
- `twin`: the simulator as a ROS 2 robot (`semg emulate ros2`).
"""
