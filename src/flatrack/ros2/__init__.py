"""flatrack on ROS 2: a node that speaks the ROS 2 wire protocol (DDS through Cyclone DDS) without ROS 2.

- :mod:`flatrack.ros2.config`: NODE.toml into a :class:`NodeConfig` (needs no extra);
- :class:`Node` (:mod:`flatrack.ros2.node`): the tracker as a ROS 2 node (needs ``[ros2]``).

See ``docs/ros2.md``.
"""

from __future__ import annotations

import importlib

from flatrack.ros2.config import NodeConfig, load_node_config, node_config_from_dict

__all__ = ["NodeConfig", "load_node_config", "node_config_from_dict", "Node"]


def __getattr__(name: str):
    # The node needs Cyclone DDS: imported on first use so that the configuration reads without it.
    if name == "Node":
        return importlib.import_module("flatrack.ros2.node").Node
    raise AttributeError(f"module 'flatrack.ros2' has no attribute {name!r}")
