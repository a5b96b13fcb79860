"""fpr_sim's QoS choices, in one place (docs/interfaces.md).

- /clock: RELIABLE, KEEP_LAST 1 (what rclpy's time source subscribes with).
- /mocap/<body>/pose: sensor data, BEST_EFFORT, KEEP_LAST 10, like a motion-capture driver.
- /fpr/ground_truth/*: RELIABLE, KEEP_LAST 10 (tests and reports must not miss samples).
- /fpr/drone<k>/command (direct mode): RELIABLE, KEEP_LAST 1, the controller's command QoS.
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
SENSOR_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
TRUTH_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
