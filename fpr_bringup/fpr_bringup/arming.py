"""The director's last check before it arms a drone (pure: no rclpy). The relay refuses what it
can judge itself (no link, no set-point stream, clock offset: fpr_mavlink_bridge); the director
also refuses a drone whose relay it does not hear, over the network, right now."""

from __future__ import annotations

LINK_NAMES = {0: "OK", 1: "DEGRADED", 2: "LOST"}  # fpr_msgs/DroneStatus.LINK_*


def arm_refusal(status, age_s: float, max_age_s: float) -> str | None:
    """Why drone `status` (fpr_msgs/DroneStatus, or None when never received; `age_s` [s] since
    it arrived) must not be armed now, or None. Healthy: a status younger than `max_age_s`, link
    OK, set-points streaming. (The clock offset's limit is the relay's: only it knows whether
    its commands carry simulated time.)"""
    if status is None:
        return "no status ever received from its relay (relay not running, or not reachable)"
    if not age_s <= max_age_s:
        return f"no status from its relay for {age_s:.1f} s (relay or network gone)"
    if status.link != 0:
        return f"autopilot link {LINK_NAMES.get(status.link, status.link)}"
    if not status.streaming:
        return "its relay streams no set-points"
    return None
