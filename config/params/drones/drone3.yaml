# Drone 3's relay (node relay3) on its onboard computer: its serial link to PX4 and its ids.
# config/graph/real.yaml and config/systemd/fpr-relay@.service read this file; docs/deploy.md.
relay3:
  ros__parameters:
    drone_index: 2
    # PX4 TELEM2 on the onboard computer's UART, or a USB adapter by its udev name, which stays
    # the same across reboots and ports (/dev/serial/by-id/usb-FTDI_..._<serial>-if00-port0)
    connection: "/dev/ttyAMA0:921600"
    source_system: 3                # the companion shares its vehicle's MAV_SYS_ID
    target_system: 3                # PX4 MAV_SYS_ID = 3
    signing_key_file: ""            # e.g. /etc/fpr/mavlink_key (32 bytes; docs/deploy.md)
    # its MOCAP body, forwarded to PX4 as external vision (EKF2), from the lab driver's topic
    vision_body: drone3
    vision_topic: /mocap/drone3/pose
    vision_topic_type: PoseStamped
