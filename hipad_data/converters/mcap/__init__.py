"""Log converters: MCAP (foxglove protobuf, nuscenes2mcap layout) and ROS 1 / ROS 2 logs (the MCAP export is
``hipad_data.export.mcap``)."""
