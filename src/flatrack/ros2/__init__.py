"""flatrack on ROS 2: bags in and out (:mod:`flatrack.ros2.bags`). See ``docs/ros2_bags.md``."""
