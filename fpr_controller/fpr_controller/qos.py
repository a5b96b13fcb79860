"""The controller's QoS choices, in one place (docs/interfaces.md).

- /fpr/state (subscribed): RELIABLE, KEEP_LAST 1: only the newest estimate matters.
- /fpr/drone<k>/command: RELIABLE, KEEP_LAST 1, VOLATILE (only the newest command counts).
- /fpr/reference, /fpr/controller/diagnostics, /diagnostics: RELIABLE, KEEP_LAST 10 (logs).
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

STATE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
LOG_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
