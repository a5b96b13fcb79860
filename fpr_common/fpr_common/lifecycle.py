"""Lifecycle requests that are not valid in a node's current state are refused, not fatal.

rclpy's change_state service passes any transition to rcl's state machine, and an id that the
current state does not have (e.g. `activate` to an unconfigured node after a failed configure)
raises RCLError "Transition is not registered" inside the executor, which ends the process.
refuse_invalid_transitions() checks the request against the current state's transitions first
and answers `success: false` (logged, naming the state and what it allows).
"""

from __future__ import annotations

from typing import Any


def transition_allowed(available: list[tuple], transition_id: int, label: str) -> bool:
    """True if `label` (when non-empty) or else `transition_id` is one of `available`, the rcl
    state machine's (id, label, start_id, start_label, goal_id, goal_label) tuples."""
    if label:
        return any(t[1] == label for t in available)
    return any(t[0] == transition_id for t in available)


def refuse_invalid_transitions(node: Any) -> None:
    """Wrap a rclpy lifecycle node's change_state service (call once, in its __init__)."""
    service = getattr(node, "_service_change_state", None)
    if service is None:  # enable_communication_interface=False: no service to guard
        return
    inner = service.callback

    def change_state(request, response):
        machine = node._state_machine
        available = list(machine.available_transitions)
        wanted_id, wanted_label = int(request.transition.id), str(request.transition.label)
        if transition_allowed(available, wanted_id, wanted_label):
            return inner(request, response)
        allowed = ", ".join(t[1] for t in available) or "none"
        node.get_logger().error(
            f"lifecycle request refused: transition {wanted_label or wanted_id} is not "
            f"possible in state {machine.current_state[1]} (possible: {allowed})"
        )
        response.success = False
        return response

    service.callback = change_state


class ConfigureOrFail:
    """Mixin for a rclpy lifecycle node (list it before the Node): on_configure runs
    `self._configure()`; a ValueError or FileNotFoundError (a bad parameter, a missing file)
    fails the transition with the error's text, any other exception too, named as unexpected
    (rclpy would swallow it). A failure is logged, kept in `last_error`, and `_teardown()` undoes
    what the configure had made; cleanup and shutdown run `_teardown()` too."""

    last_error = ""

    def declare_checked_parameters(self, table: dict[str, tuple]) -> None:
        """Declare the node's parameters from its table (fpr_common.params) and its stamp window
        (fpr_common.ros). An out-of-range or wrongly typed override, a bad stamp window (then
        the default 0.5 s) and a misspelt parameter name are kept in `_param_errors`, for
        `_configure` to refuse: a lifecycle node reports them at configure, not at start."""
        from fpr_common import params
        from fpr_common.ros import declare_stamp_window, unknown_parameters
        from fpr_common.stamp_window import StampWindow

        self._param_errors: list[str] = []
        params.declare(self, params.from_table(table), errors=self._param_errors)
        try:
            self.stamp_window = declare_stamp_window(self)
        except ValueError as exc:
            self._param_errors.append(str(exc))
            self.stamp_window = StampWindow(0.5)
        self._param_errors += unknown_parameters(self)

    def autostart(self) -> bool:
        """Configure and activate when the `autostart` parameter asks (False: a transition
        failed). Called by the node's main (fpr_common.node_main.run_node), or by fpr_container
        once the node is in its executor."""
        from rclpy.lifecycle import TransitionCallbackReturn

        if not self.get_parameter("autostart").value:
            return True
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            return False
        return self.trigger_activate() == TransitionCallbackReturn.SUCCESS

    def on_configure(self, state: Any):
        from rclpy.lifecycle import TransitionCallbackReturn

        try:
            self._configure()
        except (ValueError, FileNotFoundError) as exc:
            return self._fail(f"configure failed: {exc}")
        except Exception as exc:  # rclpy would swallow it: say what happened
            return self._fail(f"configure failed unexpectedly: {exc!r}")
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: Any):
        from rclpy.lifecycle import TransitionCallbackReturn

        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: Any):
        from rclpy.lifecycle import TransitionCallbackReturn

        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def _fail(self, text: str):
        from rclpy.lifecycle import TransitionCallbackReturn

        self.last_error = text
        self.get_logger().error(text)
        self._teardown()
        return TransitionCallbackReturn.FAILURE
