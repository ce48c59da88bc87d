"""foldwing_ros — the ROS 2 adapter over foldwing_core (the monitor node: issue 4)."""
