"""What connects the labeling core to the outside: the bus node, remote control, ROS 2, Foxglove, recording, systemd, logs."""
