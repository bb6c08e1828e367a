"""Log converters: MCAP (foxglove protobuf, nuscenes2mcap layout) and ROS 1 / ROS 2 logs; MCAP export."""
