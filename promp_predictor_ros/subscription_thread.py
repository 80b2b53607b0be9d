"""A subscription served by a thread of its own instead of the executor.

rclpy's executors rebuild their wait set and go through Python generators for
every callback: about 0.19 ms per message with the SingleThreadedExecutor of
rclpy 7.1 (Jazzy) on the development machine, a fifth of the period at 1 kHz.
A :class:`SubscriptionThread` waits on a wait set that holds only its
subscription and takes every queued message in a loop (about 0.08 ms per
message, deserialization included), while the node's executor goes on
serving its timers, services and parameters as usual. The callback then runs
in that thread: what it shares with the executor's callbacks needs a lock.

It uses the wait set and ``take_message`` of rclpy's C extension, the same
calls rclpy's own executors make (rclpy 7.1). The Events executor, which
would avoid the overhead too, does not dispatch subscriptions with the
Jazzy wheels of rclpy 7.1.6.
"""

from __future__ import annotations

import threading

from rclpy.callback_groups import CallbackGroup
from rclpy.impl.implementation_singleton import rclpy_implementation

#: Seconds the thread waits for a message before it checks whether to stop.
WAIT_TIMEOUT = 0.1


class _NotByExecutor(CallbackGroup):
    """A callback group whose entities no executor takes: a SubscriptionThread serves them."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        """Never called: no entity of this group is executed by an executor."""


class SubscriptionThread:
    """Create a subscription on ``node`` and run ``callback`` for its messages in a thread of its own.

    Parameters
    ----------
    node : rclpy.node.Node
    message_type, topic, callback, qos_profile
        As for :meth:`rclpy.node.Node.create_subscription`.
    raw : bool
        Pass the serialized bytes to ``callback`` instead of a message.
    on_error : callable, optional
        Called with the exception if ``callback`` raises one; the thread stops
        after it. By default the exception is logged through the node and the
        thread stops.

    The thread starts at once; :meth:`stop` ends it (call it before the node is
    destroyed), and so does shutting down the node's context.
    """

    def __init__(self, node, message_type, topic: str, callback, qos_profile, raw: bool = False, on_error=None):
        self.subscription = node.create_subscription(message_type, topic, callback, qos_profile,
                                                     callback_group=_NotByExecutor(), raw=raw)
        self._node = node
        self._callback = callback
        self._on_error = on_error
        self._stopping = threading.Event()
        # Not a daemon: the interpreter waits for it at exit, which it leaves within WAIT_TIMEOUT once the
        # context is shut down, rather than tearing the process down under a thread inside rcl.
        self._thread = threading.Thread(target=self._run, name=f"subscription {self.subscription.topic_name}")
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop taking messages and wait for the thread to end."""
        self._stopping.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def _run(self) -> None:
        subscription, context = self.subscription, self._node.context
        message_type, raw = subscription.msg_type, subscription.raw
        timeout_ns = int(WAIT_TIMEOUT * 1e9)
        try:
            with subscription.handle, context.handle:
                wait_set = rclpy_implementation.WaitSet(1, 0, 0, 0, 0, 0, context.handle)
                while not self._stopping.is_set() and context.ok():
                    wait_set.clear_entities()
                    wait_set.add_subscription(subscription.handle)
                    wait_set.wait(timeout_ns)
                    while not self._stopping.is_set():
                        taken = subscription.handle.take_message(message_type, raw)
                        if taken is None:
                            break
                        self._callback(taken[0])
        except Exception as error:                          # reported, not swallowed
            if self._stopping.is_set() or not context.ok():
                return                                      # shut down under our feet: nothing was lost
            if self._on_error is not None:
                self._on_error(error)
            else:
                self._node.get_logger().error(
                    f"{self.subscription.topic_name}: {type(error).__name__}: {error}; no more messages are taken")
