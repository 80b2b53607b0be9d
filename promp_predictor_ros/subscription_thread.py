"""A subscription served by a thread of its own instead of the executor, with the executor as fallback.

rclpy's executors rebuild their wait set and go through Python generators for
every callback they run. A :class:`SubscriptionThread` waits on a wait set that
holds only its subscription and takes every queued message in a loop, while the
node's executor goes on serving its timers, services and parameters as usual.
The callback then runs in that thread: what it shares with the executor's
callbacks needs a lock.

It uses the wait set and ``take_message`` of rclpy's C extension, the calls
rclpy's own executors make, which are not rclpy's public API. A
:class:`ThreadOrExecutorSubscription` uses a SubscriptionThread when those
internals are there and behave as expected, and otherwise a plain subscription
that the executor serves (:class:`ExecutorSubscription`), also when they stop
behaving as expected while it runs: with another rclpy the node is slower,
not broken.
"""

from __future__ import annotations

import threading
from enum import StrEnum

from rclpy.callback_groups import CallbackGroup
from rclpy.impl.implementation_singleton import rclpy_implementation

#: Seconds the thread waits for a message before it checks whether to stop.
WAIT_TIMEOUT = 0.1

#: What a SubscriptionThread calls of rclpy's C extension: class and methods.
INTERNALS = {
    "WaitSet": ("clear_entities", "add_subscription", "wait"),
    "Subscription": ("take_message", "__enter__", "__exit__"),
    "Context": ("__enter__", "__exit__"),
}


class InputPath(StrEnum):
    """Who takes the messages of a subscription and calls its callback."""

    THREAD = "thread"                # a SubscriptionThread
    EXECUTOR = "executor"            # the node's executor


class InternalsUnusable(RuntimeError):
    """rclpy's internals that a SubscriptionThread needs are missing or do not behave as expected."""


def missing_internals() -> str | None:
    """Which of :data:`INTERNALS` rclpy's C extension lacks, as a sentence, or None when it has them all."""
    missing = []
    for class_name, methods in INTERNALS.items():
        cls = getattr(rclpy_implementation, class_name, None)
        if cls is None:
            missing.append(class_name)
        else:
            missing += [f"{class_name}.{method}" for method in methods if not hasattr(cls, method)]
    return f"rclpy's C extension has no {', '.join(missing)}" if missing else None


def _report(node, topic: str, error: Exception, on_error) -> None:
    if on_error is not None:
        on_error(error)
    else:
        node.get_logger().error(f"{topic}: {type(error).__name__}: {error}; no more messages are taken")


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
        thread stops. Not called when the node's context has been shut down
        meanwhile (a publish in the callback then fails; the process is stopping).
    on_unusable : callable, optional
        Called with a reason (str) if rclpy's internals stop behaving as
        expected while the thread runs (it stops first, and its subscription
        takes no more messages). By default that is an error as for
        ``on_error``.

    Raises
    ------
    InternalsUnusable
        When rclpy's internals are missing or refuse the calls the thread makes
        (no subscription is left on the node then).

    The thread starts at once; :meth:`stop` ends it (call it before the node is
    destroyed), and so does shutting down the node's context.
    """

    def __init__(self, node, message_type, topic: str, callback, qos_profile, raw: bool = False, on_error=None,
                 on_unusable=None):
        reason = missing_internals()
        if reason is not None:
            raise InternalsUnusable(reason)
        self.subscription = node.create_subscription(message_type, topic, callback, qos_profile,
                                                     callback_group=_NotByExecutor(), raw=raw)
        self._node = node
        try:
            self._wait_set = self._make_wait_set()
        except (AttributeError, TypeError, ValueError) as error:
            node.destroy_subscription(self.subscription)
            raise InternalsUnusable(f"rclpy's wait set refused the subscription: {type(error).__name__}: "
                                    f"{error}") from error
        self._callback = callback
        self._on_error = on_error
        self._on_unusable = on_unusable
        self._stopping = threading.Event()
        # Not a daemon: the interpreter waits for it at exit, which it leaves within WAIT_TIMEOUT once the
        # context is shut down, rather than tearing the process down under a thread inside rcl.
        self._thread = threading.Thread(target=self._run, name=f"subscription {self.subscription.topic_name}")
        self._thread.start()

    def _make_wait_set(self):
        """A wait set of the subscription alone, waited on once without blocking (which tries the calls)."""
        subscription, context = self.subscription, self._node.context
        with subscription.handle, context.handle:
            wait_set = rclpy_implementation.WaitSet(1, 0, 0, 0, 0, 0, context.handle)
            wait_set.clear_entities()
            wait_set.add_subscription(subscription.handle)
            wait_set.wait(0)
        return wait_set

    def stop(self, timeout: float = 5.0) -> None:
        """Stop taking messages and wait for the thread to end."""
        self._stopping.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def _run(self) -> None:
        subscription, context, wait_set = self.subscription, self._node.context, self._wait_set
        message_type, raw = subscription.msg_type, subscription.raw
        expected = bytes if raw else message_type
        take = rclpy_implementation.Subscription.take_message
        timeout_ns = int(WAIT_TIMEOUT * 1e9)
        try:
            with subscription.handle, context.handle:
                while not self._stopping.is_set() and context.ok():
                    wait_set.clear_entities()
                    wait_set.add_subscription(subscription.handle)
                    wait_set.wait(timeout_ns)
                    while not self._stopping.is_set():
                        taken = take(subscription.handle, message_type, raw)
                        if taken is None:
                            break
                        if not (isinstance(taken, tuple) and taken and isinstance(taken[0], expected)):
                            raise InternalsUnusable(f"take_message returned a {type(taken).__name__}, not a "
                                                    f"tuple of a {expected.__name__} and its info")
                        try:
                            self._callback(taken[0])
                        except Exception as error:          # the callback's: reported, not swallowed
                            if not context.ok():            # it published into a context shut down meanwhile
                                return
                            _report(self._node, subscription.topic_name, error, self._on_error)
                            return
        except (AttributeError, TypeError, InternalsUnusable) as error:
            if self._stopping.is_set() or not context.ok():
                return
            reason = str(error) if isinstance(error, InternalsUnusable) else f"{type(error).__name__}: {error}"
            if self._on_unusable is not None:
                self._on_unusable(reason)
            else:
                _report(self._node, subscription.topic_name, InternalsUnusable(reason), self._on_error)
        except Exception as error:                          # reported, not swallowed
            if self._stopping.is_set() or not context.ok():
                return                                      # shut down under our feet: nothing was lost
            _report(self._node, subscription.topic_name, error, self._on_error)


class ExecutorSubscription:
    """A plain subscription that the node's executor serves, with the error handling of a SubscriptionThread.

    Takes the same arguments as :class:`SubscriptionThread` but ``on_unusable``:
    once ``callback`` has raised, ``on_error`` (or the node's log) gets the
    exception and no more messages reach ``callback``; so also after :meth:`stop`.
    """

    def __init__(self, node, message_type, topic: str, callback, qos_profile, raw: bool = False, on_error=None):
        self._node = node
        self._callback = callback
        self._on_error = on_error
        self._stopped = False
        self.subscription = node.create_subscription(message_type, topic, self._deliver, qos_profile, raw=raw)

    def _deliver(self, message) -> None:
        if self._stopped:
            return
        try:
            self._callback(message)
        except Exception as error:                          # reported, not swallowed
            self._stopped = True
            if self._node.context.ok():                     # else it published into a context shut down meanwhile
                _report(self._node, self.subscription.topic_name, error, self._on_error)

    def stop(self, timeout: float = 5.0) -> None:
        """Pass no more messages to the callback."""
        self._stopped = True


class ThreadOrExecutorSubscription:
    """A subscription taken by a :class:`SubscriptionThread` when rclpy's internals allow, else by the executor.

    Parameters
    ----------
    node, message_type, topic, callback, qos_profile, on_error
        As for :class:`SubscriptionThread`.
    thread : bool
        Take the messages in a thread of their own; False: the executor
        takes them.
    on_fallback : callable, optional
        Called with the reason when a thread was asked for but the executor
        takes the messages: at once when rclpy's internals are missing or
        refuse the thread's calls, or later, from the executor, when they
        misbehave while the thread runs (the messages queued for the thread's
        subscription are then lost).

    Attributes
    ----------
    path : InputPath
        Who takes the messages now.
    fallback_reason : str or None
        Why the executor takes them although a thread was asked for.
    """

    def __init__(self, node, message_type, topic: str, callback, qos_profile, thread: bool = True,
                 on_error=None, on_fallback=None):
        self._node = node
        self._subscribe = lambda: ExecutorSubscription(node, message_type, topic, callback, qos_profile,
                                                       on_error=on_error)
        self._on_fallback = on_fallback
        self.fallback_reason = None
        self._switch = None
        if not thread:
            self.path, self._taker = InputPath.EXECUTOR, self._subscribe()
            return
        # The switch to the executor runs in the executor, which owns the node's entities.
        self._switch = node.create_guard_condition(self._fall_back)
        try:
            self._taker = SubscriptionThread(node, message_type, topic, callback, qos_profile, on_error=on_error,
                                             on_unusable=self._on_unusable)
            self.path = InputPath.THREAD
        except InternalsUnusable as error:
            node.destroy_guard_condition(self._switch)
            self._switch = None
            self.fallback_reason = str(error)
            self.path, self._taker = InputPath.EXECUTOR, self._subscribe()
            if on_fallback is not None:
                on_fallback(self.fallback_reason)

    @property
    def subscription(self):
        return self._taker.subscription

    def _on_unusable(self, reason: str) -> None:
        """From the thread, which has stopped: switch in the executor."""
        self.fallback_reason = reason
        self._switch.trigger()

    def _fall_back(self) -> None:
        if self.path is InputPath.EXECUTOR:
            return
        self._taker.stop()
        self._node.destroy_subscription(self._taker.subscription)
        self.path, self._taker = InputPath.EXECUTOR, self._subscribe()
        if self._on_fallback is not None:
            self._on_fallback(self.fallback_reason)

    def stop(self, timeout: float = 5.0) -> None:
        """Stop taking messages (and the thread, if one takes them)."""
        self._taker.stop(timeout)
