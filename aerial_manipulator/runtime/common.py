"""Shared node infrastructure: QoS, the graph node base class, guarded callbacks, ``main()``.

* QoS (DESIGN.md): sensor streams best-effort depth 10 (:data:`SENSOR_QOS`); commands and
  control outputs reliable depth 10 (:data:`COMMAND_QOS`); subscribers that must accept both
  a best-effort and a reliable publisher subscribe best-effort (:data:`SUBSCRIBE_ANY_QOS`,
  with a 50-sample queue of their own) — a reliable subscriber on a best-effort publisher
  receives nothing.
* :class:`GraphNode`: declares its typed, ranged parameters (:mod:`.params`), refuses to
  start on an unknown key, loads the vehicle build, publishes ``/diagnostics``
  (:mod:`.diagnostics`), and wraps every subscription callback so that a
  :class:`~.convert.RejectedMessage` or a domain error is counted by reason, logged
  rate-limited and the message dropped: nothing on the wire crashes a node.
* :func:`run`: the standard ``main()`` — ``rclpy.init`` with the command line, one
  single-threaded executor (:mod:`.executor`) for one or several nodes, clean exit on SIGINT/SIGTERM, exit code 2
  and a one-line reason on stderr when a node refuses to start.

At 400 lines: QoS, the node base class and ``main()`` are what every executable imports
together.
"""
from __future__ import annotations

import os
import sys
import time
from typing import Callable, Sequence

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import uninstall_signal_handlers

from aerial_manipulator.dds import apply_dds_defaults
from aerial_manipulator.errors import AerialManipulatorError, ConfigError
from aerial_manipulator.runtime.convert import (FRAME_CHECKED, RejectedMessage, StampGuard,
                                             empty_frame)
from aerial_manipulator.runtime.diagnostics import Diagnostics
from aerial_manipulator.runtime.executor import LeanExecutor
from aerial_manipulator.runtime.intra import GraphPublisher, Input, IntraProcessBus
from aerial_manipulator.runtime.params import NodeParams, ParameterSet, unknown_overrides
from aerial_manipulator.vehicle_config import load_vehicle_config

SENSOR_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST,
                        depth=10, durability=DurabilityPolicy.VOLATILE)
COMMAND_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                         depth=10, durability=DurabilityPolicy.VOLATILE)
#: Subscribers keep 50 samples (100 ms at 500 Hz): the offered QoS of the streams stays
#: depth 10 (DESIGN.md), but a subscriber's queue is its own, and on a busy 2-core machine a
#: process descheduled for more than 20 ms lost the oldest of a depth-10 queue: a probe on
#: the processes graph missed 71 of 14 000 ``angular_acceleration`` samples in 30 s at 500 Hz,
#: none with 50.
SUBSCRIBE_ANY_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT,
                               history=HistoryPolicy.KEEP_LAST, depth=50,
                               durability=DurabilityPolicy.VOLATILE)
#: The same queue for a reliable 500 Hz stream a node must not miss (sim_node's answers):
#: KEEP_LAST overwrites the oldest unread sample whatever the reliability. With both at 50,
#: ``bench_graph --seconds 60`` left 1 of 30 000 ticks unanswered across processes (73–422
#: with depth 10, in runs on the same shared host).
SUBSCRIBE_RELIABLE_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                                    history=HistoryPolicy.KEEP_LAST, depth=50,
                                    durability=DurabilityPolicy.VOLATILE)
EXIT_REFUSED = 2
STARTUP_ERRORS = (AerialManipulatorError, ParameterException, InvalidParameterTypeException,
                  InvalidParameterValueException)


class GraphNode(Node):
    """Base of the graph's nodes. Subclasses set ``PARAMS`` (a :class:`NodeParams` subclass).

    Parameters
    ----------
    name : str
        Default node name (``-r __node:=…`` renames).
    context : rclpy.context.Context, optional
        Private context (tests); default the global one.
    check_unknown : bool
        Refuse to start on a parameter override no declaration claims. The composed
        executable turns it off per node and checks the union of all nodes instead.
    parameter_overrides : list of rclpy.parameter.Parameter, optional
        In-process overrides (tests), merged over the command line's.
    intra_process : IntraProcessBus, optional
        The bus of the process' nodes (:mod:`.intra`): this node's publishers and inputs
        join it, and topics published in the process are delivered without DDS.
    """

    PARAMS: type[NodeParams] = NodeParams

    def __init__(self, name: str, *, context=None, check_unknown: bool = True,
                 parameter_overrides=None, intra_process: IntraProcessBus | None = None) -> None:
        self._bus = intra_process
        self.inputs: list[Input] = []   # every subscription (rclpy's /clock one included)
        super().__init__(name, context=context, parameter_overrides=parameter_overrides)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        try:
            self.vehicle = load_vehicle_config(self._vehicle_config_override())
        except ConfigError as exc:
            raise ConfigError(f'{self.get_name()}: parameter vehicle_config: {exc}') from None
        defaults = {'vehicle_config': self.vehicle.source, **self.vehicle_defaults(self.vehicle)}
        try:
            self.params_set = ParameterSet(self, self.PARAMS, defaults=defaults,
                                           on_change=self._params_changed)
        except ConfigError as exc:
            raise ConfigError(f'{self.get_name()}: parameter {exc}') from None
        if check_unknown:
            bad = unknown_overrides(self, self.params_set.names)
            if bad:
                raise ConfigError(f'{self.get_name()}: parameter {bad[0]}: unknown key '
                                  f'(known: {sorted(self.params_set.names)})')
        self.diag = Diagnostics(self, self.params.diagnostics_period_s)
        self._stamp_guards: dict[str, StampGuard] = {}
        self.matchers: list = []   # the node's StampMatchers (they join): told of refusals
        self._frame_empty_warned: set[str] = set()
        self._rx_ns: int | None = None   # node clock at the arrival of the message in hand

    # ------------------------------------------------------------------ entities
    def create_publisher(self, msg_type, topic, qos_profile, *, event_callbacks=None, **kw):
        """rclpy's, without its default QoS-event handlers unless asked for (see
        :meth:`create_subscription`)."""
        if event_callbacks is None:
            event_callbacks = PublisherEventCallbacks(use_default_callbacks=False)
        kw.setdefault('publisher_class', GraphPublisher)   # in-process delivery (.intra)
        pub = super().create_publisher(msg_type, topic, qos_profile,
                                       event_callbacks=event_callbacks, **kw)
        if self._bus is not None and isinstance(pub, GraphPublisher):
            self._bus.add_publisher(pub)
        return pub

    def create_subscription(self, msg_type, topic, callback, qos_profile, *,
                            event_callbacks=None, **kw):
        """rclpy's, without its default QoS-event handlers unless asked for.

        rclpy gives every publisher and subscription two event handlers (incompatible QoS,
        incompatible type) that only log; each is one more waitable the executor adds to its
        wait set on every wake-up, and at 500 Hz that rebuild is most of a node's time
        (``bench_graph --profile``: ~96 handlers per rebuild in the composed graph). The
        incompatible-QoS check is done instead by :class:`~.diagnostics.Diagnostics` from
        the graph, once per diagnostics period.

        Every subscription is also kept as an :class:`~.intra.Input` (:attr:`inputs`) and, with
        a bus, joins it: rclpy's own ``/clock`` subscription too, so that in a composed
        process the clock reaches the nodes in order with the samples it times (over DDS it
        came up to 0.5 s behind the in-process samples, which were then refused as from the
        future)."""
        raw = kw.pop('raw', False)
        sub = self.dds_subscription(msg_type, topic, callback, qos_profile, raw=raw,
                                    event_callbacks=event_callbacks, **kw)
        inp = Input(self, msg_type, sub.topic_name, callback, qos_profile, raw, sub)
        self.inputs.append(inp)
        # a callback that also takes the message info stays on DDS (the bus has none to give)
        if self._bus is not None and sub._callback_type is sub.CallbackType.MessageOnly:
            self._bus.add_input(inp)
        return sub

    def destroy_subscription(self, subscription) -> bool:
        """rclpy's, and the :class:`~.intra.Input` made with it leaves :attr:`inputs` and the
        bus — also when the bus already serves it in-process and its DDS reader is gone
        (rclpy's TimeSource destroys its ``/clock`` subscription when ``use_sim_time`` is
        turned off)."""
        inp = next((i for i in self.inputs if i.created_with is subscription), None)
        if inp is None:
            return super().destroy_subscription(subscription)
        self.inputs.remove(inp)
        if self._bus is not None:
            self._bus.remove_input(inp)
        if inp.subscription is not None:
            return super().destroy_subscription(inp.subscription)
        return True

    def dds_subscription(self, msg_type, topic, callback, qos_profile, *, raw: bool = False,
                         event_callbacks=None, **kw):
        """rclpy's ``create_subscription`` without the default event handlers, and no
        :class:`~.intra.Input` (the bus re-creates a DDS reader with it)."""
        if event_callbacks is None:
            event_callbacks = SubscriptionEventCallbacks(use_default_callbacks=False)
        return super().create_subscription(msg_type, topic, callback, qos_profile,
                                           event_callbacks=event_callbacks, raw=raw, **kw)

    # ------------------------------------------------------------------ parameters
    def _vehicle_config_override(self) -> str | None:
        """The ``vehicle_config`` override if it is a non-empty string (else the default;
        a wrongly typed one is refused by the parameter declaration that follows)."""
        p = self._parameter_overrides.get('vehicle_config')
        return p.value if p is not None and isinstance(p.value, str) and p.value else None

    def vehicle_defaults(self, cfg) -> dict:
        """Hook: parameter defaults taken from the vehicle build (name → value)."""
        return {}

    @property
    def params(self):
        """The current parameter values (a frozen instance of ``PARAMS``)."""
        return self.params_set.values

    def _params_changed(self, new) -> None:
        self.diag.set_period(new.diagnostics_period_s)
        for g in self._stamp_guards.values():
            g.max_future_ns = int(new.max_future_stamp_s * 1e9)
        self.on_params_changed(new)

    def on_params_changed(self, new) -> None:
        """Hook: apply an accepted runtime parameter change (already validated)."""

    # ------------------------------------------------------------------ time
    def now_ns(self) -> int:
        """Node clock (ROS time: /clock under ``use_sim_time``), ns. Read from the clock's
        handle: ``Clock.now()`` builds a ``Time`` object, and the graph reads the clock a
        few dozen times per control tick."""
        return self._clock.handle.get_now().nanoseconds

    def clock_simulated(self) -> bool:
        """True while the node clock is ``/clock`` (``use_sim_time``), not the system's. Read
        from the clock's handle, as :meth:`now_ns` (the property wraps it in the handle's
        context: 3× the cost, and the matcher asks on every sample)."""
        return self._clock.handle.get_ros_time_override_is_enabled()

    def steady_timer(self, period_s: float, callback, *, autostart: bool = True):
        """A wall-clock (steady) timer, independent of ``/clock``: for timeouts of a graph
        that may be in lockstep, where sim time stops while the simulator waits."""
        return self.create_timer(period_s, callback, clock=self._steady, autostart=autostart)

    def steady_ns(self) -> int:
        """The steady clock of :meth:`steady_timer`, ns (rcl's steady time is
        CLOCK_MONOTONIC, which ``time.monotonic_ns`` reads without an rclpy ``Time``)."""
        return time.monotonic_ns()

    # ------------------------------------------------------------------ inputs
    def check_stamp(self, topic: str, stamp_ns: int) -> int:
        """Per-topic stamp checks (zero, backwards, duplicate, future) against the node clock
        when the message being handled arrived (read once per message: :meth:`guarded`);
        returns the stamp."""
        now = self._rx_ns
        return self._stamp_guards[topic].check(stamp_ns, self.now_ns() if now is None else now)

    def subscribe(self, msg_type, topic: str, handler: Callable, *, qos=SUBSCRIBE_ANY_QOS,
                  nominal_rate_hz: float | None = None, stale_after_s: float | None = None,
                  raw: bool = False):
        """Subscribe with the guarded callback: received/rejected counted, errors contained.
        ``raw``: the handler gets the message's CDR — bytes, or in a composed process the
        :class:`~.cdr.Encoded` a node there published — to decode with a ``convert.*_from_cdr``
        (the control path's hot topics, :mod:`.cdr` says why). Returns the :class:`~.intra.Input`
        (in a composed process it may be served without DDS, :mod:`.intra`)."""
        self.diag.add_input(topic, nominal_rate_hz=nominal_rate_hz, stale_after_s=stale_after_s)
        if topic not in self._stamp_guards:   # subscribed again: stamps still move forward
            self._stamp_guards[topic] = StampGuard(max_future_s=self.params.max_future_stamp_s)
        self.create_subscription(msg_type, topic, self.guarded(
            topic, handler, frame_checked=msg_type in FRAME_CHECKED), qos, raw=raw)
        inp = self.inputs[-1]
        inp.takes_encoded = raw   # the handlers decode with convert's *_from_cdr (.cdr codecs)
        self.diag.watch_qos(topic, inp)
        return inp

    def destroy_node(self) -> None:
        if self._bus is not None:
            self._bus.remove_node(self)
            self._bus = None
        super().destroy_node()

    def guarded(self, topic: str, handler: Callable, *, frame_checked: bool = False) -> Callable:
        """Wrap ``handler(msg)``: count, catch RejectedMessage / domain errors, drop, log; a
        refused sample whose stamp was read releases what waits for it (:attr:`matchers`);
        ``frame_checked``: an accepted empty ``header.frame_id`` is counted and warned once
        per topic (:func:`~.convert.check_frame`)."""
        def callback(msg) -> None:
            self._rx_ns = now = self.now_ns()
            self.diag.received(topic, now)
            try:
                handler(msg)
                if frame_checked and empty_frame(msg):
                    self._frame_empty(topic)
            except RejectedMessage as exc:
                self.rejected(topic, exc.reason, str(exc))
                if exc.stamp_ns is not None:
                    for m in self.matchers:
                        m.refuse(topic, exc.stamp_ns)
            except AerialManipulatorError as exc:
                self.rejected(topic, 'invalid', str(exc))
            except Exception as exc:  # a bug must not take the control path down with it
                if not self.context.ok():   # shut down under the callback (SIGINT): no bug
                    return
                self.diag.internal_error(f'{topic}: {type(exc).__name__}: {exc}')
                self.get_logger().error(f'internal error on {topic}: {type(exc).__name__}: '
                                        f'{exc}', throttle_duration_sec=self._throttle())
            finally:
                self._rx_ns = None
        return callback

    def _frame_empty(self, topic: str) -> None:
        self.diag.event(f'frame_empty.{topic}')
        if topic not in self._frame_empty_warned:
            self._frame_empty_warned.add(topic)
            self.get_logger().warning(
                f"{topic}: header.frame_id '' taken as the contract's frame (DESIGN.md); "
                'set it in the publisher to silence this (warned once per topic)')

    def rejected(self, topic: str, reason: str, text: str) -> None:
        """Count a rejection by reason and log it, rate-limited."""
        self.diag.reject(topic, reason, text)
        self.get_logger().warning(
            f'{topic}: dropped ({text}); {self.diag.rejected_count()} rejected so far',
            throttle_duration_sec=self._throttle())

    def warn(self, text: str) -> None:
        """A rate-limited warning (one call site: one throttle)."""
        self.get_logger().warning(text, throttle_duration_sec=self._throttle())

    def _throttle(self) -> float:
        return max(self.params.log_throttle_s, 1e-3)


# --------------------------------------------------------------------------- running

NodeFactory = Callable[..., Node]


def _refuse(prog: str, why: str) -> int:
    why = why.removeprefix(f'{prog}: ')
    print(f'{prog}: refused to start: {why}', file=sys.stderr, flush=True)
    return EXIT_REFUSED


def build_nodes(factories: Sequence[NodeFactory], *, context=None,
                intra_process: bool = False) -> list[Node]:
    """Construct several nodes; with more than one, an override is unknown only if no node
    declares it, and ``intra_process`` connects an :class:`~.intra.IntraProcessBus` between
    them. Raises ConfigError (named key) or the node's own start-up error."""
    composed = len(factories) > 1
    bus = IntraProcessBus() if composed and intra_process else None
    nodes: list[Node] = []
    try:
        for f in factories:
            kw = {} if bus is None else {'intra_process': bus}
            nodes.append(f(context=context, check_unknown=not composed, **kw))
        if composed:
            known = set().union(*(set(n._parameters) for n in nodes))
            for n in nodes:
                bad = unknown_overrides(n, known)
                if bad:
                    raise ConfigError(f'parameter {bad[0]}: unknown key (no node here '
                                      f'declares it)')
            served = bus.topics() if bus is not None else {}
            if served:
                nodes[0].get_logger().info('in-process delivery: ' + ', '.join(
                    f'{t} (x{n})' for t, n in sorted(served.items())))
    except BaseException:
        for n in nodes:
            n.destroy_node()
        raise
    return nodes


def run(factories: Sequence[NodeFactory], args: Sequence[str] | None = None, *,
        prog: str = 'node', intra_process: bool = False) -> int:
    """Init rclpy with ``args`` (the command line), build the nodes (``intra_process``:
    :func:`build_nodes`), spin them on one single-threaded executor (:func:`make_executor`,
    :data:`EXECUTOR_ENV`) until SIGINT/SIGTERM; return the process exit code."""
    args = list(sys.argv if args is None else args)
    apply_dds_defaults()
    try:
        rclpy.init(args=args)
    except Exception as exc:  # malformed --ros-args or params file: rcl says why
        return _refuse(prog, f'bad --ros-args: {exc}'.replace('\n', ' '))
    try:
        executor = make_executor(os.environ.get(EXECUTOR_ENV, 'lean'))
        lean = isinstance(executor, LeanExecutor)
        if intra_process and not lean:
            print(f'{prog}: in-process delivery off: it needs the lean executor '
                  f'({EXECUTOR_ENV}=lean), which takes a ready subscription until it is empty',
                  file=sys.stderr, flush=True)
        nodes = build_nodes(factories, intra_process=intra_process and lean)
    except STARTUP_ERRORS as exc:
        rclpy.try_shutdown()
        return _refuse(prog, str(exc).replace('\n', ' '))
    spin_nodes(nodes, executor=executor)
    return 0


#: Environment variable choosing the executables' executor: ``lean`` (default,
#: :class:`~.executor.LeanExecutor`) or ``single`` (rclpy's SingleThreadedExecutor, the
#: escape hatch should the lean one ever misbehave with a future rclpy).
EXECUTOR_ENV = 'AERIAL_MANIPULATOR_EXECUTOR'


def make_executor(kind: str, *, context=None):
    """The single-threaded executor named ``kind`` (``lean`` or ``single``)."""
    if kind == 'lean':
        return LeanExecutor(context=context)
    if kind == 'single':
        return SingleThreadedExecutor(context=context)
    raise ConfigError(f'{EXECUTOR_ENV}={kind!r}: expected lean or single')


def spin_nodes(nodes, *, executor=None) -> None:
    """Spin ``nodes`` on one single-threaded ``executor`` (default: the one
    :data:`EXECUTOR_ENV` names, :class:`~.executor.LeanExecutor` unless it says otherwise)
    until SIGINT/SIGTERM, then destroy them and shut rclpy down (a shutdown racing a
    callback counts as the clean stop).

    The first step of the stop is to uninstall rclpy's signal handlers, before the executor
    is shut down. rclpy's C handler only posts a semaphore; a thread of its own then
    triggers every executor's SIGINT guard condition. Python raises KeyboardInterrupt in
    the main thread as soon as it next runs bytecode, so when the signal lands while a
    callback runs, the main thread reaches ``executor.shutdown()`` — which destroys that
    guard condition — while the signal thread may still be about to trigger it. Triggering
    a destroyed Fast DDS guard condition locks freed memory: the signal thread blocks for
    good, and the process then hangs at exit, where rclpy joins that thread. Uninstalling
    first joins the thread while the guard condition still exists (a trigger in progress
    completes; one not yet begun is skipped), so nothing can touch it afterwards."""
    if executor is None:
        executor = make_executor(os.environ.get(EXECUTOR_ENV, 'lean'))
    for n in nodes:
        executor.add_node(n)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # SIGINT/SIGTERM shut the context down (rclpy's signal handler) while a callback was
        # publishing or the executor was building its wait set: rclpy then raises RCLError
        # ("context is invalid") instead of ExternalShutdownException. That is the clean
        # stop, exit 0; any error while the context is still up is a real one.
        if rclpy.ok():
            raise
    finally:
        uninstall_signal_handlers()   # before the executor's guard conditions go (docstring)
        executor.shutdown()
        for n in nodes:
            bus = getattr(n, '_bus', None)
            if bus is not None:
                bus.close()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()


def main_for(factory: NodeFactory, prog: str) -> Callable[[], None]:
    """A console-script ``main()`` running one node."""
    def main(args: Sequence[str] | None = None) -> None:
        sys.exit(run([factory], args, prog=prog))
    return main
