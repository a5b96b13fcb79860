"""The relay's QoS choices, in one place (sensor data best-effort, commands reliable
keep-last 1).

- commands (/fpr/drone<k>/command): RELIABLE, KEEP_LAST 1, VOLATILE. Only the newest set-point
  matters; reliable so that a controller publishing reliably can connect.
- status (/fpr/drone<k>/status): BEST_EFFORT, KEEP_LAST 5, VOLATILE, like sensor data: a late
  status is worthless. Subscribers must be best-effort too (a reliable subscriber does not match).
- diagnostics (/diagnostics): RELIABLE, KEEP_LAST 10, what diagnostic_aggregator and
  rqt_robot_monitor subscribe with.
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
STATUS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=5,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
DIAGNOSTICS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
