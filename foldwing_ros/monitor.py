"""``monitor``: the live flutter monitor node ``foldwing_monitor`` (docs/ros.md).

A thin ROS 2 adapter over :class:`foldwing_ros.logic.MonitorLogic`: the input table
(:mod:`foldwing_ros.inputs`) gives the subscriptions, the parameter table
(:mod:`foldwing_ros.parameters`) the parameters, the thresholds and the grid; the
outputs publish the logic's :class:`~foldwing_ros.logic.Status`, and ``/diagnostics``
comes from pure task functions of the node's state (:mod:`foldwing_ros.diagnostics`).
The expensive work never runs in a callback: the envelope is loaded or built by
:class:`~foldwing_ros.envelope_service.EnvelopeService` (a thread driving spawned
workers), the exact refinement runs in a child process
(:class:`~foldwing_ros.worker.ExactWorker`), and the recording is drained by the
recorder's own thread (:class:`~foldwing_ros.session.Session`).

Threads (:mod:`foldwing_ros.runner`): the input subscriptions are on a companion node
(``<name>_io``) spun by a lean wait-set loop; this node's services, timer and parameter
services by a single-threaded executor.  One lock guards the logic: every input is
recorded and applied under it, and the margins of the inputs the loop took in one round
(at most one per topic) are evaluated and recorded once, after them, so a recorded
session replays in order.

Run:  ``ros2 run foldwing_ros monitor --ros-args --params-file config/monitor.yaml``
or ``python -m foldwing_ros.monitor``.
"""
from __future__ import annotations

import functools
import json
import math
import sys
import threading
import time
from typing import Optional

import rclpy
import rclpy.exceptions
import rclpy.parameter
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from std_msgs.msg import Bool, Float64, Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger

import foldwing_core

from . import parameters as P
from . import topics as T
from .diagnostics import (ExactStats, LatencyStats, NodeState, latency_values, log_severity,
                          monitor_updater, status_line, to_msg)
from .envelope import ExactFlutter, ExactState, envelope_key, load_wing, short, wing_key
from .envelope_service import EnvelopeService
from .inputs import INPUTS, Input, message_class
from .logic import MonitorLogic, SequenceGaps, Status, snapshot
from .runner import MonitorRunner, main
from .session import Session
from .worker import ExactWorker

__all__ = ["FlutterMonitor", "MonitorRunner", "main", "PACKAGE_VERSION"]

PACKAGE_VERSION = foldwing_core.__version__

LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def _descriptor(p: P.Param) -> ParameterDescriptor:
    """Dynamic typing, so that a wrong type reaches :func:`parameters.check_parameter`
    (rclpy's own message for it names neither the parameter nor its range)."""
    kw = {}
    if isinstance(p.range, tuple) and isinstance(p.default, float):
        kw["floating_point_range"] = [FloatingPointRange(
            from_value=float(p.range[0]), to_value=float(p.range[1]), step=0.0)]
    elif isinstance(p.range, tuple):
        kw["integer_range"] = [IntegerRange(from_value=int(p.range[0]),
                                            to_value=int(p.range[1]), step=1)]
    return ParameterDescriptor(name=p.name, description=p.description,
                               read_only=p.read_only, dynamic_typing=True, **kw)


def _guarded(fn):
    """A callback that logs and counts an unexpected exception instead of letting it
    stop the executor (the node never crashes on input); a service returns its response."""
    @functools.wraps(fn)
    def wrapper(self, *args):
        try:
            return fn(self, *args)
        except Exception as exc:                                  # pragma: no cover
            self._internal_error(fn.__name__, exc)
            return args[-1] if fn.__name__.startswith("_srv") else None
    return wrapper


class FlutterMonitor(Node):
    """The flutter monitor (node name ``foldwing_monitor``); see the module docstring."""

    def __init__(self, **kwargs):
        # undeclared names reach _validate, which refuses them with a reason (rclpy's own
        # refusal names no alternative); nothing undeclared is ever accepted
        kwargs.setdefault("allow_undeclared_parameters", True)
        super().__init__("foldwing_monitor", **kwargs)
        # guards self.logic and orders the recording: every change of the logic and
        # the messages it causes are written under it, so a replay sees them in order
        self._lock = threading.RLock()
        self._started = False             # recording.enabled := true starts it once up
        self._closing = False
        self.internal_errors, self.last_internal_error = 0, ""
        self.session = Session(self.get_logger(), serialize=T.cdr_serializer())
        self._declare()
        p = self._p
        self.logic = MonitorLogic(P.settings(self._values()), fold_joint=p("fold_joint"))
        self._last_t = 0
        self._t_lock = threading.Lock()
        self._sim_time = bool(p("use_sim_time"))
        self._last_level = self._last_warning = self._last_pwarning = None
        self._last_log = 0.0
        self._gaps = {i.name: SequenceGaps() for i in INPUTS}
        self.dropped = {i.name: 0 for i in INPUTS}
        self.latency = LatencyStats(budget_ns=self._budget_ns())
        self._pending: list = []             # message infos of inputs applied, not yet published
        self.defer_outputs = False           # set by MonitorRunner: its InputLoop flushes
        self._mail_exact: list = []
        self._mail_lock = threading.Lock()
        self.updater = monitor_updater()
        self.envelopes = EnvelopeService(self.logic, self._lock, self.get_logger(),
                                         self._publish_config)
        # callback groups (they matter if the node is composed into a multi-threaded
        # executor): the timer; ~/check (reentrant, answers beside everything else); the
        # control services; the inputs (on the io node, which has its own loop)
        self._g_in, self._g_io, self._g_ctl = (MutuallyExclusiveCallbackGroup()
                                               for _ in range(3))
        self._g_check = ReentrantCallbackGroup()
        pub = self.create_publisher
        self.pub_damping = pub(Float64, "~/damping_margin", RELIABLE)
        self.pub_flutter = pub(Float64, "~/flutter_speed", RELIABLE)
        self.pub_margin = pub(Float64, "~/speed_margin", RELIABLE)
        self.pub_warning = pub(Bool, "~/flutter_warning", LATCHED)
        self.pub_modes = pub(Float64MultiArray, "~/modes", RELIABLE)
        self.pub_p_damping = pub(Float64, "~/predicted/damping_margin", RELIABLE)
        self.pub_p_flutter = pub(Float64, "~/predicted/flutter_speed", RELIABLE)
        self.pub_p_margin = pub(Float64, "~/predicted/speed_margin", RELIABLE)
        self.pub_p_warning = pub(Bool, "~/predicted/flutter_warning", LATCHED)
        self.pub_envelope = pub(Float64MultiArray, "~/envelope", LATCHED)
        self.pub_exact_state = pub(Float64MultiArray, "~/exact/state", RELIABLE)
        self.pub_exact_flutter = pub(Float64MultiArray, "~/exact/flutter", RELIABLE)
        self.pub_config = pub(String, "~/config", LATCHED)
        self.pub_diag = pub(DiagnosticArray, "/diagnostics", RELIABLE)
        self._latched = (self.pub_warning, self.pub_p_warning, self.pub_envelope, self.pub_config)
        # published by the input thread and by the timer: publisher → stamp of the last sent
        self._shared = {p: 0 for p in (self.pub_warning, self.pub_p_damping, self.pub_p_flutter,
                                       self.pub_p_margin, self.pub_p_warning)}
        self._shared_lock = threading.Lock()
        # The inputs live on a companion node without parameter or type-description
        # services ("<name>_io", same namespace), spun by its own loop: rclpy rebuilds
        # the wait set of all of a node's entities per message, and this node's ~15
        # would cut the input rate 4x (docs/ros.md §2).  Its name derives from this
        # node's and it ignores the command line (`-r __node:=NAME` would give both
        # nodes NAME); the topics are resolved here, with this node's remappings.
        self.topics = {i.name: self._input_topic(i) for i in INPUTS}       # '' = off
        self.io = rclpy.create_node(
            f"{self.get_name()}_io", namespace=self.get_namespace(), context=self.context,
            use_global_arguments=False, start_parameter_services=False,
            parameter_overrides=[
                rclpy.parameter.Parameter("start_type_description_service", value=False)])
        #: input name → its subscription's callback (msg, info)
        self.on_input = {i.name: self._input_callback(i) for i in INPUTS if self.topics[i.name]}
        for inp in INPUTS:
            if inp.name in self.on_input:
                self.io.create_subscription(message_class(inp.type_name), self.topics[inp.name],
                                            self.on_input[inp.name], qos_profile_sensor_data,
                                            callback_group=self._g_io)
        self.create_service(Trigger, "~/check", self._srv_check, callback_group=self._g_check)
        self.create_service(SetBool, "~/set_recording", self._srv_recording,
                            callback_group=self._g_ctl)
        self.create_service(Trigger, "~/reload", self._srv_reload, callback_group=self._g_ctl)
        self._next_diag = 0.0                 # monotonic s of the next periodic /diagnostics
        self._diag_key: Optional[tuple] = None  # (level, recording status) last published
        self._timer = self.create_timer(1.0 / p("publish_rate"), self._on_timer,
                                        callback_group=self._g_in)
        # recording first: a start-up value that cannot be honoured ends the start
        # (exit 2) before any thread or process is started
        if p("recording.enabled") and not self._start_recording():
            raise ValueError(f"recording.enabled = true: {self.session.error}")
        self.exact = ExactWorker(self._exact_state_cb, self._exact_flutter_cb,
                                 rate=p("exact_rate") or 1.0)
        self._exact_on = p("exact_rate") > 0
        self._started = True
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._applied)
        self._request_envelope(reason="start-up")
        self.get_logger().info(
            f"foldwing_monitor {PACKAGE_VERSION}: wing {p('wing')!r}, model {p('aero_model')}, "
            f"inputs {', '.join(t for t in self.topics.values() if t)}; envelope "
            f"{self.logic.requested_key[:12]} being loaded or built: the level is STALE "
            f"until it is ready")

    # ------------------------------------------------------------------ parameters
    def _p(self, name: str):
        return self.get_parameter(name).value

    def _values(self) -> dict:
        return {n: self._p(n) for n in P.PARAMETERS}

    def _input_topic(self, inp: Input) -> str:
        """The fully qualified, remapped name of input ``inp`` (parameter
        ``topics.<name>``; '' = off if optional); ValueError naming the parameter."""
        value = self._p(f"topics.{inp.name}")
        if inp.optional and value == "":
            return ""
        try:
            return self.resolve_topic_name(value)
        except Exception as exc:                       # rclpy's RCLError
            why = str(exc).replace("failed to resolve name: ", "").split(", at /")[0]
            raise ValueError(f"topics.{inp.name} = {short(value)} is not a valid topic name: "
                             f"{why}") from None

    def _declare(self) -> None:
        overrides = getattr(self, "_parameter_overrides", {})
        for p in P.PARAMETERS.values():
            try:
                self.declare_parameter(p.name, p.default, _descriptor(p))
            except (rclpy.exceptions.ParameterException, TypeError) as exc:
                got = f" = {short(overrides[p.name].value)}" if p.name in overrides else ""
                raise ValueError(f"{p.name}{got} is invalid: it must be {P.allowed(p.name)}"
                                 ) from exc
        res = self._validate([self.get_parameter(n) for n in P.PARAMETERS])
        if not res.successful:
            raise ValueError(res.reason)
        for name in overrides:      # -p, --params-file of names nobody declared
            if not self.has_parameter(name):
                raise ValueError(P.unknown_parameter(name))

    def _validate(self, params) -> SetParametersResult:
        """Types, ranges and cross-field checks; reject with a reason that names the
        parameter and what it accepts (the old value is kept)."""
        new = {p.name: p.value for p in params}
        try:
            for name, value in new.items():
                if name not in P.PARAMETERS and not self.has_parameter(name):
                    raise ValueError(P.unknown_parameter(name))
                why = P.check_parameter(name, value)
                if why:
                    raise ValueError(why)
            P.check_together(new, self._p)
            self._check_recording(new)
        except (ValueError, TypeError) as exc:
            why = " ".join(str(exc).split())               # one line, of bounded length
            return SetParametersResult(successful=False, reason=why if len(why) <= 400
                                       else why[:399] + "…")
        return SetParametersResult(successful=True)

    def _check_recording(self, new: dict) -> None:
        """``recording.directory`` usable and not changed under a session;
        ``recording.enabled := true`` starts the session here, last: refused unless
        the node then records."""
        directory = new.get("recording.directory", self._p("recording.directory"))
        if "recording.directory" in new:
            why = P.directory_problem(directory)
            if why:
                raise ValueError(why)
            if self.session.active and directory != self._p("recording.directory"):
                raise ValueError(f"recording.directory cannot change while recording to "
                                 f"{self.session.recorder.path}: stop recording first")
        if new.get("recording.enabled") is True and self._started and not self.session.active:
            if not self._start_recording(directory, new.get(
                    "recording.flush_period", self._p("recording.flush_period"))):
                raise ValueError(f"recording.enabled = true refused: {self.session.error}")

    def _applied(self, params) -> None:
        names = {p.name for p in params}
        if "use_sim_time" in names:
            self._sim_time = bool(self._p("use_sim_time"))
        if names & (set(P.SETTINGS_PARAMS.values()) | {"fold_joint"}):
            with self._lock:
                self.logic.settings = P.settings(self._values())
                self.logic.fold_joint = self._p("fold_joint")
                self._publish_config()
        if "publish_rate" in names:
            self._timer.cancel()
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(1.0 / self._p("publish_rate"), self._on_timer,
                                            callback_group=self._g_in)
        if "latency_budget_ms" in names:
            self.latency.budget_ns = self._budget_ns()
        if "exact_rate" in names:
            self._exact_on = self._p("exact_rate") > 0
            self.exact.rate = self._p("exact_rate") or 1.0
        if names & set(P.ENVELOPE_PARAMS):
            self._request_envelope(reason="parameter change")
        rec = self.session.recorder
        if "recording.flush_period" in names and rec is not None:
            rec.flush_period = float(self._p("recording.flush_period"))
            rec.poll_period = min(rec.poll_period, rec.flush_period)
        # recording.enabled := true started the recording in _validate (or was refused)
        if "recording.enabled" in names and not self._p("recording.enabled"):
            self._stop_recording()

    def _budget_ns(self) -> int:
        return int(round(float(self._p("latency_budget_ms")) * 1e6))

    # ------------------------------------------------------------------ envelope, exact
    def _request_envelope(self, reason: str) -> None:
        p = self._p
        self.envelopes.request(p("wing"), p("aero_model"), P.grid(self._values()),
                               p("envelope.cache_dir"), bool(p("envelope.use_cache")),
                               int(p("envelope.workers")), reason)

    def _envelope_ready(self, env, info: dict) -> None:
        self.exact.set_envelope(env)
        self.get_logger().info(
            f"envelope {env.key[:12]} ready ({info['source']}; {info['seconds']:.2f} s): "
            f"{info['wing']}, {info['aero_model']}, U_crit {float(env.critical_speed.min()):.3f}"
            f" … {float(env.critical_speed.max()):.3f} m/s over ψ = 0 … 90°")
        self._publish(self.pub_envelope, T.envelope_msg(env), self._now())
        self._publish_config()

    def _exact_state_cb(self, res: ExactState, key: str) -> None:
        with self._mail_lock:
            self._mail_exact.append(("state", res, key))

    def _exact_flutter_cb(self, res: ExactFlutter, key: str) -> None:
        with self._mail_lock:
            self._mail_exact.append(("flutter", res, key))

    def _take_exact(self, t: int, later: list) -> None:
        with self._mail_lock:
            mail, self._mail_exact = self._mail_exact, []
        env = self.logic.envelope
        for kind, res, key in mail:
            if env is not None and key == env.key and kind == "state":
                self.logic.on_exact(res, t)
                self._publish(self.pub_exact_state, T.exact_state_msg(res), t, later)
            elif env is not None and key == env.key:
                self.logic.on_exact_flutter(res, t)
                self._publish(self.pub_exact_flutter, T.exact_flutter_msg(res), t, later)

    # ------------------------------------------------------------------ time, publishing
    def _clock_ns(self) -> int:
        """The node's clock, ns.  Without ``use_sim_time`` the system clock, read
        directly: rclpy's ``Clock.now()`` builds a Time object, 10-100 µs on the input
        path with cold caches."""
        return self.get_clock().now().nanoseconds if self._sim_time else time.time_ns()

    def _now(self) -> int:
        """Receive/evaluation time, ns, strictly increasing (replay aligns on it)."""
        with self._t_lock:
            self._last_t = t = max(self._clock_ns(), self._last_t + 1)
            return t

    def _publish(self, pub, msg, t: int, later: Optional[list] = None) -> None:
        """Record ``msg`` at ``t`` (in order, under the lock) and send it: now, or once
        the lock is released, from the list ``later``."""
        if later is None:
            self._send(pub, msg, t)
        else:
            later.append((pub, msg, t))
        self.session.write(pub.topic_name, T.TYPE_OF[type(msg)], msg, t)

    def _send(self, pub, msg, t: int) -> bool:
        """Publish ``msg``, stamped ``t``.  On a topic that both the input thread (under
        the lock) and the timer (after it) publish, only if no newer message went out
        on it.  True if published."""
        if pub not in self._shared:
            pub.publish(msg)
            return True
        with self._shared_lock:
            if t <= self._shared[pub]:
                return False
            pub.publish(msg)
            self._shared[pub] = t
            return True

    def _internal_error(self, where: str, exc: Exception) -> None:
        self.internal_errors += 1
        self.last_internal_error = f"{where}: {type(exc).__name__}: {exc}"
        self.get_logger().error(f"internal error in {self.last_internal_error}",
                                throttle_duration_sec=1.0)

    # ------------------------------------------------------------------ inputs
    def _input_callback(self, inp: Input):
        """The subscription callback of ``inp``: count drops, record, apply (under the
        lock); then publish the margins (a state input, once per round of the input
        loop: :meth:`flush_inputs`) or the prediction (a command)."""
        apply, args, topic, name = getattr(self.logic, inp.method), inp.args, \
            self.topics[inp.name], inp.name

        def on_message(msg, info) -> None:
            try:
                with self._lock:
                    t = self._now()
                    self._count_drops(name, info)
                    self.session.write(topic, inp.type_name, msg, t)
                    apply(*args(msg), t)
                    if not inp.state:
                        self._publish_prediction(self.logic.evaluate(t), t)
                        return
                    self._pending.append(info)
                    if not self.defer_outputs:
                        self._flush_locked()
            except Exception as exc:                                  # pragma: no cover
                self._internal_error(f"on {name}", exc)
        return on_message

    def _count_drops(self, name: str, info) -> None:
        try:
            n = int(info["publication_sequence_number"])
        except (KeyError, TypeError, ValueError):
            return
        self.dropped[name] += self._gaps[name].add(n)

    @_guarded
    def flush_inputs(self) -> None:
        """Evaluate and publish once for the inputs applied since the last flush: a fold
        angle and an airspeed sent together arrive together, and publishing after each
        would make the second wait for the first one's three publishes (0.3–0.5 ms)."""
        with self._lock:
            if self._pending:
                self._flush_locked()

    def _flush_locked(self) -> None:
        t = self._now()
        st = self.logic.evaluate(t)
        self._publish(self.pub_damping, Float64(data=float(st.damping_margin)), t)
        self._publish(self.pub_flutter, Float64(data=float(st.flutter_speed)), t)
        self._publish(self.pub_margin, Float64(data=float(st.speed_margin)), t)
        self.latency.add(time.time_ns(), self._pending)   # source timestamp → published
        self._pending.clear()
        if st.warning != self._last_warning:
            self._publish(self.pub_warning, Bool(data=st.warning), t)
            self._last_warning = st.warning
        if self._exact_on and math.isfinite(st.fold_angle) and math.isfinite(st.airspeed):
            self.exact.request(st.fold_angle, st.airspeed)
        self._note_level(st)

    def _publish_prediction(self, st: Status, t: int, later: Optional[list] = None) -> None:
        pr = st.prediction
        if self.logic.command.t_any is None:
            return
        self._publish(self.pub_p_damping, Float64(data=float(pr.damping_margin)), t, later)
        self._publish(self.pub_p_flutter, Float64(data=float(pr.flutter_speed)), t, later)
        self._publish(self.pub_p_margin, Float64(data=float(pr.speed_margin)), t, later)
        self._publish(self.pub_p_warning, Bool(data=bool(pr.warning)), t, later)
        if pr.warning != self._last_pwarning:
            self._last_pwarning = pr.warning
            if pr.warning:
                self.get_logger().warning(
                    f"predicted: fold to {math.degrees(pr.fold_angle):.1f}° at the current "
                    f"airspeed is NOT safe: {pr.reason}")

    # ------------------------------------------------------------------ timer
    @_guarded
    def _on_timer(self) -> None:
        """Under the lock (the inputs wait on it): the logic and the recording, in order.
        The DDS publishes after it (each about 0.1 ms to a matched reader), ~/modes,
        ~/exact/*, ~/flutter_warning, ~/predicted/* (unless the input thread has sent a
        newer one), and /diagnostics (about 60 key-values: at diagnostics_rate, or at
        once on a change of level or recording status)."""
        if self._closing:
            return
        now = time.monotonic()
        periodic = now >= self._next_diag
        if periodic:
            with self._lock:
                copy = self.latency.copy()
            lat = latency_values(copy)         # outside the lock
        later: list = []
        with self._lock:
            ready = self.envelopes.poll()
            if ready is not None:
                self._envelope_ready(*ready)
            self._take_exact(self._now(), later)
            t = self._now()
            st = self.logic.evaluate(t)
            self._publish(self.pub_warning, Bool(data=st.warning), t, later)
            self._last_warning = st.warning
            self._publish(self.pub_modes, T.modes_msg(st), t, later)
            self._publish_prediction(st, t, later)
            key = (st.level,) + self.session.key()
            if periodic or key != self._diag_key:
                state = self._node_state(st, lat if periodic else
                                         latency_values(self.latency.copy()))
                self._publish(self.pub_diag, to_msg(self.updater.run(state), t), t, later)
                self._diag_key = key
                self._next_diag = now + 1.0 / float(self._p("diagnostics_rate"))
        for item in later:
            self._send(*item)
        failed = self.session.failed()
        if failed:       # the recorder stopped by itself (disk full): so does the parameter
            self.get_logger().error(f"{failed}; monitoring continues")
            self._stop_recording()
            self.set_parameters([rclpy.parameter.Parameter("recording.enabled", value=False)])
        self._note_level(st)
        period = float(self._p("log_period"))
        if period > 0 and time.monotonic() - self._last_log >= period:
            self._last_log = time.monotonic()
            self._log_status(st)

    def _node_state(self, st: Status, latency: dict) -> NodeState:
        """What the diagnostics read (under the lock)."""
        ex = self.exact
        return NodeState(
            fqn=self.get_fully_qualified_name(), wing=str(self._p("wing")),
            aero_model=str(self._p("aero_model")), status=st, counts=self.logic.counts(),
            envelope_state=self.logic.envelope_state, dropped=dict(self.dropped),
            latency=latency, internal_errors=self.internal_errors,
            last_internal_error=self.last_internal_error, recording=self.session.state(),
            exact=ExactStats(self._exact_on, self._p("exact_rate"), ex.computed, ex.errors,
                             ex.restarts, ex.last_seconds, ex.last_error))

    def _log_status(self, st: Status) -> None:
        getattr(self.get_logger(), log_severity(st))(status_line(st))

    def _note_level(self, st: Status) -> None:
        if st.level != self._last_level:
            self._last_level = st.level
            self._log_status(st)

    # ------------------------------------------------------------------ config, recording
    def _config_dict(self, with_snapshot: bool = False) -> dict:
        """The ~/config document: what the logic runs with (replay rebuilds it from this)."""
        env, lg = self.logic.envelope, self.logic
        d = {"package_version": PACKAGE_VERSION, "core_version": foldwing_core.__version__,
             "node": self.get_fully_qualified_name(), "wing": self._p("wing"),
             "aero_model": self._p("aero_model"), "grid": P.grid(self._values()).__dict__,
             "settings": dict(lg.settings.__dict__), "fold_joint": lg.fold_joint,
             "topics": dict(self.topics), "envelope_key": env.key if env is not None else "",
             "envelope_doc": env.doc if env is not None else None,
             "envelope_state": lg.envelope_state, "envelope_stale": lg.envelope_stale,
             "envelope_requested": lg.requested_key}
        if with_snapshot:
            d["snapshot"] = snapshot(lg)
        return d

    def _config_msg(self, with_snapshot: bool = False) -> String:
        return String(data=json.dumps(self._config_dict(with_snapshot), sort_keys=True))

    def _publish_config(self) -> None:
        with self._lock:
            self._publish(self.pub_config, self._config_msg(), self._now())

    def _metadata(self) -> dict:
        try:
            wing_fields = wing_key(load_wing(self._p("wing")))
        except ValueError:
            wing_fields = {}
        cfg = self._config_dict()
        return {"foldwing": {
            "package": "foldwing_ros", "package_version": PACKAGE_VERSION,
            "core_version": foldwing_core.__version__, "node": cfg["node"],
            "wing": cfg["wing"], "wing_fields": json.dumps(wing_fields),
            "aero_model": cfg["aero_model"], "grid": json.dumps(cfg["grid"]),
            "envelope_key": cfg["envelope_key"],
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "config": json.dumps(cfg)}}

    def _start_recording(self, directory: Optional[str] = None,
                         flush_period: Optional[float] = None) -> str:
        """Start a session file (default: the parameters'); its path, or '' with
        ``session.error`` set.  The latched state goes first, so a replay starts from it."""
        with self._lock:
            env = self.logic.envelope
            first = [(self.pub_config.topic_name, "std_msgs/msg/String",
                      self._config_msg(with_snapshot=True))]
            if env is not None:
                first.append((self.pub_envelope.topic_name, "std_msgs/msg/Float64MultiArray",
                              T.envelope_msg(env)))
            return self.session.start(
                self._p("recording.directory") if directory is None else directory,
                self._p("recording.flush_period") if flush_period is None else flush_period,
                self._metadata(), {pub.topic_name: pub.qos_profile.reliability ==
                                   ReliabilityPolicy.RELIABLE for pub in self._latched},
                first, self._now())

    def _stop_recording(self) -> str:
        with self._lock:
            rec = self.session.detach()
        return self.session.finish(rec)

    # ------------------------------------------------------------------ services
    @_guarded
    def _srv_check(self, request, response):
        with self._lock:
            st = self.logic.evaluate(max(self._clock_ns(), self._last_t), commit=False)
        response.success = st.safe
        response.message = json.dumps(st.check_dict(), sort_keys=True)
        return response

    @_guarded
    def _srv_recording(self, request, response):
        """The same as setting ``recording.enabled``: one path, so the parameter and
        the service always agree."""
        if request.data:
            res, = self.set_parameters([rclpy.parameter.Parameter("recording.enabled",
                                                                  value=True)])
            response.success = bool(res.successful and self.session.active)
            response.message = (self.session.recorder.path if response.success
                                else res.reason or self.session.error)
            return response
        path = self._stop_recording()
        self.set_parameters([rclpy.parameter.Parameter("recording.enabled", value=False)])
        response.success = True
        response.message = path if path else "was not recording"
        if self.session.error and path:
            response.message = f"{path} ({self.session.error})"
        return response

    @_guarded
    def _srv_reload(self, request, response):
        try:
            key, _ = envelope_key(load_wing(self._p("wing")), self._p("aero_model"),
                                  P.grid(self._values()))
        except ValueError as exc:
            response.success, response.message = False, str(exc)
            return response
        self._request_envelope(reason="~/reload")
        response.success = True
        response.message = f"loading envelope {key[:12]} (old one serves, flagged, until ready)"
        return response

    def close(self) -> None:
        """Stop workers, finish the recording (idempotent)."""
        if self._closing:
            return
        self._closing = True
        self.envelopes.close()
        self.exact.stop()
        self._stop_recording()


if __name__ == "__main__":
    sys.exit(main())
