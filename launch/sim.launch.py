"""The whole loop on a simulated field: sim_vehicle -> camera_node -> mpc_controller ->
can_bridge -> (CAN, through can_hub) -> the ECU emulator inside sim_vehicle.

    ros2 launch lettuce_harvester sim.launch.py
    ros2 launch lettuce_harvester sim.launch.py field_file:=/path/field.yaml camera:=ideal
    ros2 launch lettuce_harvester sim.launch.py actuators:=direct      # no CAN in the loop
    ros2 launch lettuce_harvester sim.launch.py rviz:=true             # and watch it in RViz

The bridge and the emulated ECU run in different processes, so the default CAN bus is
python-can-remote (``interface: remote``) through ``can_hub``, which this file starts on
127.0.0.1 (it never listens beyond loopback, and no frame leaves the machine);
``can_interface:=socketcan can_channel:=vcan0`` uses a Linux vcan instead. Every node gets
its component's params file, then config/nodes.yaml, then the launch arguments; parameters
are read per node here (see lettuce_harvester/nodes/launch_support.py), so ``namespace:=``
keeps them.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.substitutions import ExecutableInPackage

from launch import LaunchDescription
from lettuce_harvester.nodes.launch_support import as_bool, hub_port, node_parameters

PACKAGE = "lettuce_harvester"


def _config(name: str) -> str:
    return os.path.join(get_package_share_directory(PACKAGE), "config", name)


ARGUMENTS = [
    ("namespace", "", "namespace pushed onto every node and relative topic"),
    ("mpc_params", _config("mpc.yaml"), "mpc_controller params file"),
    ("camera_params", _config("camera.yaml"), "camera_node params file"),
    ("can_params", _config("can_bridge.yaml"), "can_bridge params file"),
    ("sim_params", _config("sim_vehicle.yaml"), "sim_vehicle params file"),
    ("nodes_params", _config("nodes.yaml"), "the adapters' node.* params file"),
    ("field_file", "", "field YAML (config/fields/*.yaml schema); empty: the scenario"),
    ("scenario", "paper", "built-in row used when field_file is empty"),
    ("camera", "rendered", "rendered: images through camera_node; ideal: detections direct"),
    ("actuators", "virtual", "virtual: through can_bridge and the ECU emulator; direct"),
    ("can_interface", "remote", "python-can interface shared by bridge and ECU (remote: "
     "through can_hub on loopback; socketcan: vcan0)"),
    ("can_channel", "ws://127.0.0.1:54701/", "python-can channel shared by bridge and ECU "
     "(remote: the can_hub URL, started here on its port)"),
    ("use_sim_time", "true", "sim_vehicle publishes /clock, the others follow it"),
    ("real_time_factor", "1.0", "simulated seconds per wall second (with use_sim_time)"),
    ("lockstep", "false", "pace the simulation to the controller (with use_sim_time)"),
    ("rviz", "false", "start rviz2 with share/lettuce_harvester/rviz/sim.rviz (needs rviz2)"),
    ("rviz_config", os.path.join(get_package_share_directory(PACKAGE), "rviz", "sim.rviz"),
     "RViz config file for rviz:=true"),
    ("harvest_log_file", "", "mpc_controller's per-head harvest log (JSON Lines); empty: off"),
]


def _setup(context, *args, **kwargs):
    arg = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    ns = arg["namespace"]
    sim_time = as_bool(arg["use_sim_time"])
    nodes_file = arg["nodes_params"]
    bus = {"bus.interface": arg["can_interface"], "bus.channel": arg["can_channel"]}
    sim = {"sim.field_file": arg["field_file"], "sim.scenario": arg["scenario"],
           "sim.camera": arg["camera"], "sim.actuators": arg["actuators"],
           "node.can_interface": arg["can_interface"], "node.can_channel": arg["can_channel"],
           "node.publish_clock": sim_time, "node.lockstep": as_bool(arg["lockstep"]),
           "node.real_time_factor": float(arg["real_time_factor"])}
    mpc = {"node.harvest_log_file": arg["harvest_log_file"]} if arg["harvest_log_file"] else {}
    if sim_time:
        # /clock is published after the step's data, on its own topic: on a busy machine the
        # controller's clock can lag the stamps by a few steps, F times that at real-time
        # factor F; allow half a wall second of it before an input counts as from the future
        mpc["node.max_future_s"] = min(10.0, max(0.1, 0.5 * float(arg["real_time_factor"])))
    specs = [
        ("sim_vehicle", [arg["sim_params"], nodes_file], sim, False),
        ("camera_node", [arg["camera_params"], nodes_file], {}, sim_time),
        ("mpc_controller", [arg["mpc_params"], nodes_file], mpc, sim_time),
        ("can_bridge", [arg["can_params"], nodes_file], bus, sim_time),
    ]
    actions = []
    port = hub_port(arg["can_interface"], arg["can_channel"])
    if port is not None and arg["actuators"] == "virtual":
        # not a ROS node: a plain process holding the shared bus on 127.0.0.1:<port>
        actions.append(ExecuteProcess(
            cmd=[ExecutableInPackage("can_hub", PACKAGE), "--port", str(port)],
            name="can_hub", output="screen"))
    for name, files, overrides, use_sim_time in specs:
        params = node_parameters(name, files, overrides, use_sim_time)
        actions.append(Node(package=PACKAGE, executable=name, name=name, namespace=ns,
                            parameters=[params], output="screen"))
    # rviz2 only when asked for: a machine without it still launches with rviz:=false
    actions.append(Node(package="rviz2", executable="rviz2", name="rviz2", namespace=ns,
                        arguments=["-d", arg["rviz_config"]],
                        parameters=[{"use_sim_time": sim_time}], output="screen",
                        condition=IfCondition(LaunchConfiguration("rviz"))))
    return actions


def generate_launch_description():
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, default, text in ARGUMENTS]
        + [OpaqueFunction(function=_setup)])
