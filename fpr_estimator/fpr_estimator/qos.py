"""QoS of this package's topics, chosen in one place (docs/interfaces.md)."""

from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

#: MOCAP poses and configurations: best effort, keep last 10
SENSOR = QoSProfile(
    reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=10
)
#: /fpr/state: reliable, keep last 1
STATE = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1)
#: drone commands: reliable, keep last 1
COMMAND = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=1
)
#: /diagnostics: reliable, keep last 10
DIAGNOSTICS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10
)
