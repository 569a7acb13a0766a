"""The harvester: camera_node, mpc_controller and can_bridge (socketcan) on the machine.

    ros2 launch lettuce_harvester harvester.launch.py
    ros2 launch lettuce_harvester harvester.launch.py can_interface:=can1 namespace:=h1 \
        mpc_params:=/path/tuned_mpc.yaml

Needs a camera driver publishing ``camera/image_raw`` (+ ``camera/camera_info`` if
``use_camera_info:=true``) and odometry on ``odom`` (REP-103, see
lettuce_harvester/nodes/conversions.py); bring the CAN interface up first
(``ip link set can0 up type can bitrate 500000 restart-ms 100``). can_bridge configures and
activates itself (``node.autostart``); ``autostart:=false`` leaves it to a lifecycle
manager. Parameters are read per node here (see lettuce_harvester/nodes/launch_support.py),
so ``namespace:=`` keeps them.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription
from lettuce_harvester.nodes.launch_support import as_bool, node_parameters

PACKAGE = "lettuce_harvester"


def _config(name: str) -> str:
    return os.path.join(get_package_share_directory(PACKAGE), "config", name)


ARGUMENTS = [
    ("namespace", "", "namespace pushed onto every node and relative topic"),
    ("mpc_params", _config("mpc.yaml"), "mpc_controller params file"),
    ("camera_params", _config("camera.yaml"), "camera_node params file"),
    ("can_params", _config("can_bridge.yaml"), "can_bridge params file"),
    ("nodes_params", _config("nodes.yaml"), "the adapters' node.* params file"),
    ("can_interface", "can0", "socketcan interface of the actuator ECU"),
    ("use_camera_info", "false", "take the intrinsics from camera/camera_info"),
    ("autostart", "true", "can_bridge configures and activates itself"),
    ("image_transport", "raw", "camera_node input: raw (camera/image_raw) or compressed "
     "(camera/image_raw/compressed)"),
    ("publish_odom_tf", "false", "mpc_controller broadcasts odom -> base_link from odom "
     "(when the odometry source does not)"),
    ("harvest_log_file", "", "mpc_controller's per-head harvest log (JSON Lines); empty: off"),
]


def _setup(context, *args, **kwargs):
    arg = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    nodes_file = arg["nodes_params"]
    specs = [
        ("camera_node", [arg["camera_params"], nodes_file],
         {"node.use_camera_info": as_bool(arg["use_camera_info"]),
          "node.image_transport": arg["image_transport"]}),
        ("mpc_controller", [arg["mpc_params"], nodes_file],
         {"node.publish_odom_tf": as_bool(arg["publish_odom_tf"]),
          **({"node.harvest_log_file": arg["harvest_log_file"]}
             if arg["harvest_log_file"] else {})}),
        ("can_bridge", [arg["can_params"], nodes_file],
         {"bus.interface": "socketcan", "bus.channel": arg["can_interface"],
          "node.autostart": as_bool(arg["autostart"])}),
    ]
    return [Node(package=PACKAGE, executable=name, name=name, namespace=arg["namespace"],
                 parameters=[node_parameters(name, files, overrides)], output="screen")
            for name, files, overrides in specs]


def generate_launch_description():
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, default, text in ARGUMENTS]
        + [OpaqueFunction(function=_setup)])
