"""``monitor``: the live flutter monitor node ``foldwing_monitor`` (docs/ros.md).

A thin ROS 2 adapter: subscriptions feed :class:`foldwing_ros.logic.MonitorLogic`
(envelope look-ups, microseconds), publishers and services report its
:class:`~foldwing_ros.logic.Status`.  The expensive work never runs in an
executor callback:

* the envelope is built (or loaded from the disk cache) by a plain thread that
  drives spawned worker processes, and handed over through a mailbox;
* the exact refinement of the current state runs in a child process
  (:class:`foldwing_ros.worker.ExactWorker`);
* recording is a bounded deque, drained and serialized every 0.1 s by the recorder's
  own thread (nothing on the input path wakes it);

Threads: the input subscriptions are on a companion node (``foldwing_monitor_io``)
spun by a lean wait-set loop (:class:`InputLoop`); this node's services, timer and
parameter services by a single-threaded executor (:class:`MonitorRunner`).  One lock guards the
logic: every input is recorded and applied under it, and the margins of the inputs
the loop took in one round (at most one per topic) are evaluated and recorded once,
after them, so a recorded session replays in order.  ``~/check`` answers from the same logic
(microseconds under the lock), also while the envelope is being rebuilt.
Callback groups (mutually exclusive for the timer and the control services,
reentrant for ``~/check``) take effect when the node is spun by a
MultiThreadedExecutor (``FOLDWING_EXECUTOR=multi``).

Run:  ``ros2 run foldwing_ros monitor --ros-args --params-file config/monitor.yaml``
or ``python -m foldwing_ros.monitor``.
"""
from __future__ import annotations

import collections
import difflib
import gc
import json
import math
import os
import signal
import struct
import sys
import threading
import time
from typing import Optional

import numpy as np
import rclpy
import rclpy.exceptions
import rclpy.parameter
import rclpy.signals
import rclpy.utilities
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                              SingleThreadedExecutor)
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64, Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger

import foldwing_core
from foldwing_core import (MODELS, Envelope, EnvelopeBuild, ExactFlutter, ExactState, Grid,
                           envelope_key, wing_key)

from . import topics as T
from .envelope_service import (default_cache_dir, load_cached, load_wing, save_cached, short,
                               start_build)
from .logic import (ERROR, OK, STALE, WARN, Mailbox, MonitorLogic, SequenceGaps, Settings,
                    Status, snapshot)
from .msgdefs import cdr_size
from .recorder import Recorder, qos_yaml, session_filename
from .worker import ExactWorker

__all__ = ["FlutterMonitor", "MonitorRunner", "main", "PACKAGE_VERSION"]

PACKAGE_VERSION = foldwing_core.__version__

LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)

#: parameters whose change needs a new envelope
ENVELOPE_PARAMS = ("wing", "aero_model", "n_modes", "envelope.fold_step_deg",
                   "envelope.u_max", "envelope.speed_step")
SETTINGS_PARAMS = ("warn_speed_margin", "critical_speed_margin", "min_damping_ratio",
                   "hysteresis", "stale_timeout")


def _frange(lo, hi):
    return [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]


def _irange(lo, hi):
    return [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]


#: name → (default, description, range or None, read_only)
PARAMETERS = {
    "wing": ("duke", "preset name (duke, goland) or path to a YAML/JSON wing file", None, False),
    "aero_model": ("unsteady", "aerodynamic model: steady | quasi_steady | unsteady", None, False),
    "n_modes": (6, "number of still-air modes tracked", _irange(1, 12), False),
    "envelope.fold_step_deg": (2.0, "envelope fold-angle grid step, deg", _frange(0.5, 45.0), False),
    "envelope.u_max": (60.0, "envelope top airspeed, m/s (above it: outside the envelope)",
                       _frange(1.0, 1000.0), False),
    "envelope.speed_step": (0.5, "envelope airspeed grid step, m/s", _frange(0.05, 10.0), False),
    "envelope.workers": (2, "processes used to build the envelope (a rebuild while one "
                         "serves uses at most cpu_count - 1)", _irange(1, 16), False),
    "envelope.cache_dir": ("", "envelope cache directory ('' = $XDG_CACHE_HOME/foldwing/envelopes)",
                           None, False),
    "envelope.use_cache": (True, "load/save the envelope from/to the cache", None, False),
    "warn_speed_margin": (0.15, "warn when U > (1 - this) * U_crit", _frange(0.0, 0.99), False),
    "critical_speed_margin": (0.05, "ERROR when U > (1 - this) * U_crit", _frange(0.001, 0.99),
                              False),
    "min_damping_ratio": (0.0, "warn when the least modal damping ratio is below this",
                          _frange(-1.0, 0.99), False),
    "hysteresis": (0.02, "the warning clears only this far above its threshold (speed margin; "
                         "x0.1 for a positive min_damping_ratio)", _frange(0.0, 0.49), False),
    "stale_timeout": (0.5, "s without fold_angle or airspeed -> STALE", _frange(0.01, 3600.0),
                      False),
    "publish_rate": (10.0, "Hz of flutter_warning, modes, predicted/*, and of the checks for a "
                           "change of level (then diagnostics go out at once)",
                     _frange(0.1, 1000.0), False),
    "diagnostics_rate": (2.0, "Hz of /diagnostics when nothing changes (a change of level or "
                              "of recording status is published at the next publish_rate tick)",
                         _frange(0.1, 1000.0), False),
    "exact_rate": (20.0, "Hz limit of exact refinements of the current state (0 = off)",
                   _frange(0.0, 1000.0), False),
    "log_period": (0.0, "s between one-line status logs (0 = only on level changes)",
                   _frange(0.0, 3600.0), False),
    "latency_budget_ms": (2.0, "input -> margins published budget, ms: /diagnostics counts the "
                               "inputs over it since start-up", _frange(0.01, 1000.0), False),
    "recording.enabled": (False, "record the session to MCAP", None, False),
    "recording.directory": (".", "directory of foldwing_<UTC>.mcap session files", None, False),
    "recording.flush_period": (0.5, "s between chunk flushes (at most this much is lost on a "
                                    "crash)", _frange(0.05, 1.0), False),
    "fold_joint": ("fold", "name of the fold hinge in joint_states", None, False),
    "thread_priority": (0, "SCHED_FIFO priority of the node's threads at start-up (0 = normal "
                           "scheduling; needs CAP_SYS_NICE or an rtprio limit)", _irange(0, 99),
                        True),
    "topics.fold_angle": ("fold_angle", "fold angle input (std_msgs/Float64, rad)", None, True),
    "topics.airspeed": ("airspeed", "airspeed input (std_msgs/Float64, m/s)", None, True),
    "topics.fold_angle_command": ("fold_angle_command",
                                  "commanded fold angle (std_msgs/Float64, rad)", None, True),
    "topics.joint_states": ("joint_states", "optional sensor_msgs/JointState input ('' = off)",
                            None, True),
}


def allowed(name: str) -> str:
    """What parameter ``name`` accepts, in words (for rejection reasons)."""
    default, _, rng, ro = PARAMETERS[name]
    if name == "aero_model":
        text = "one of " + ", ".join(MODELS)
    elif name == "wing":
        text = "a preset name (duke, goland) or a .yaml/.yml/.json wing file"
    elif isinstance(default, bool):
        text = "true or false"
    elif isinstance(default, (int, float)):
        lo, hi = rng[0].from_value, rng[0].to_value
        kind = "an integer" if isinstance(default, int) else "a floating-point number"
        text = f"{kind} in [{lo:g}, {hi:g}]"
    else:
        text = "a string"
    return text + (" (read-only: set it at start-up)" if ro else "")


def unknown_parameter(name: str) -> str:
    """The reason an unknown parameter is refused, with the nearest known name."""
    near = difflib.get_close_matches(name, list(PARAMETERS), n=1, cutoff=0.6)
    hint = f" (did you mean {near[0]!r}?)" if near else " (`ros2 param list` shows the known ones)"
    return f"unknown parameter {short(name)}{hint}: this node does not declare it"


def directory_problem(directory: str) -> Optional[str]:
    """None if ``directory`` (``~`` expanded) is an existing directory this process
    can create files in, else why not (naming ``recording.directory``).  It is not
    created: a mistyped path must not quietly become a new directory."""
    d = os.path.expanduser(str(directory))
    what = f"recording.directory = {short(directory)}"
    if not d.strip():
        return f"{what} is empty: it must be an existing, writable directory"
    if not os.path.exists(d):
        return f"{what} does not exist: it must be an existing, writable directory"
    if not os.path.isdir(d):
        return f"{what} is not a directory: it must be an existing, writable directory"
    if not os.access(d, os.W_OK | os.X_OK):
        return f"{what} is not writable by this process: it must be an existing, writable directory"
    return None


def check_parameter(name: str, value) -> Optional[str]:
    """None if ``value`` is a valid value of parameter ``name`` on its own (type and
    range), else the reason, naming the parameter and what it accepts.  The
    descriptors use dynamic typing so that a wrong type reaches this check: rclpy's
    own message for it does not name the parameter."""
    if name not in PARAMETERS:
        return None
    default, _, rng, _ = PARAMETERS[name]
    if type(value) is not type(default):
        hint = (f" (write {value}.0)" if isinstance(default, float) and type(value) is int
                else "")
        return f"{name} = {short(value)} has the wrong type{hint}: it must be {allowed(name)}"
    if rng is not None:
        lo, hi = rng[0].from_value, rng[0].to_value
        if not (lo <= value <= hi):                     # also NaN
            return f"{name} = {short(value)} is out of range: it must be {allowed(name)}"
    if isinstance(default, str) and name in ("fold_joint", "recording.directory") and \
            not value.strip():
        return f"{name} is empty: it must be a non-empty string"
    return None


#: the core's Grid names → the parameters they come from
_GRID_NAMES = (("fold_step_deg", "envelope.fold_step_deg"), ("u_max", "envelope.u_max"),
               ("du", "envelope.speed_step"))


_CDR_LE = b"\x00\x01\x00\x00"                 # encapsulation: plain CDR, little endian
_pack_f64 = struct.Struct("<d").pack


def _cdr(msg) -> bytes:
    """CDR bytes of ``msg``, cut to its exact length (rclpy may append padding).
    Float64 and Bool, nearly all of a recording, are packed here: rclpy's
    ``serialize_message`` costs 11 µs a message warm and 0.2 ms cold."""
    kind = type(msg)
    if kind is Float64:
        return _CDR_LE + _pack_f64(msg.data)
    if kind is Bool:
        return _CDR_LE + (b"\x01" if msg.data else b"\x00")
    return serialize_message(msg)[:cdr_size(msg)]


def _guarded(fn):
    """A callback that logs and counts an unexpected exception instead of
    letting it stop the executor (the node never crashes on input)."""
    import functools

    @functools.wraps(fn)
    def wrapper(self, *args, **kwargs):
        try:
            return fn(self, *args, **kwargs)
        except Exception as exc:                                  # pragma: no cover
            self.internal_errors += 1
            self.last_internal_error = f"{fn.__name__}: {type(exc).__name__}: {exc}"
            self.get_logger().error(f"internal error in {self.last_internal_error}",
                                    throttle_duration_sec=1.0)
            return kwargs.get("response", args[-1] if fn.__name__.startswith("_srv") else None)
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
        self.internal_errors = 0
        self.last_internal_error = ""
        self._declare()
        p = self._p
        self.logic = MonitorLogic(self._settings(), fold_joint=p("fold_joint"))
        self._last_t = 0
        self._t_lock = threading.Lock()
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        self._last_level: Optional[int] = None
        self._last_warning: Optional[bool] = None
        self._last_pwarning: Optional[bool] = None
        self._last_log = 0.0
        self._closing = False
        self._gaps: dict[str, SequenceGaps] = {}      # per input topic
        self._latency: collections.deque = collections.deque(maxlen=2000)   # ns
        # of each of those: DDS source timestamp → reception in this process (the
        # transport's share), or -1 if the message info has no reception time
        self._delivery: collections.deque = collections.deque(maxlen=2000)  # ns
        # since start-up: inputs timed, and of them over latency_budget_ms (a whole
        # run's tail, which the last 2000 cannot give)
        self._lat_total = 0
        self._lat_over = 0
        self._budget_ns = self._latency_budget_ns()
        self._pending: list = []             # message infos of inputs applied, not yet published
        self.defer_outputs = False           # set by MonitorRunner when its InputLoop flushes
        self.dropped: dict[str, int] = {}
        self.recorder: Optional[Recorder] = None
        self.recording_error = ""
        self.recorded_files: list[str] = []
        self._mail_env = Mailbox()                    # gen, (env, info) from the builder
        self._mail_exact: list = []
        self._mail_lock = threading.Lock()
        self._build: Optional[EnvelopeBuild] = None   # the latest request's, while it runs
        self._build_lock = threading.Lock()
        self._env_spec: Optional[dict] = None         # what the active envelope was built for

        # callback groups (they matter when this node is spun by a MultiThreadedExecutor):
        # the timer; ~/check (reentrant, answers beside everything else); the control
        # services.  The inputs have their own group on the io node (its own loop).
        # The logic itself is guarded by self._lock.
        self._g_in = MutuallyExclusiveCallbackGroup()
        self._g_io = MutuallyExclusiveCallbackGroup()
        self._g_check = ReentrantCallbackGroup()
        self._g_ctl = MutuallyExclusiveCallbackGroup()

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
        self._latched = {self.pub_warning, self.pub_p_warning, self.pub_envelope, self.pub_config}
        # published by the input thread and by the timer: publisher → stamp of the last sent
        self._shared = {p: 0 for p in (self.pub_warning, self.pub_p_damping, self.pub_p_flutter,
                                       self.pub_p_margin, self.pub_p_warning)}
        self._shared_lock = threading.Lock()

        # The input subscriptions live on a companion node without parameter services
        # ("<name>_io", same namespace), spun by its own loop (InputLoop):
        # rclpy rebuilds the wait set of every entity of a node per message,
        # and the ~15 service/timer entities of this node would cut the input rate it
        # can take by 4x (docs/ros.md).  Outputs are still published by this node.
        # No ~/get_type_description service either: the input loop spins subscriptions
        # only.  Its name derives from this node's, and it ignores the command line's
        # arguments (a `-r __node:=NAME` would give both nodes NAME); the topic names are
        # resolved here instead, with this node's remappings, so `-r airspeed:=…` works.
        topic = {t: self._input_topic(t) for t in
                 ("fold_angle", "airspeed", "fold_angle_command", "joint_states")}
        self.io = rclpy.create_node(
            f"{self.get_name()}_io", namespace=self.get_namespace(), context=self.context,
            use_global_arguments=False, start_parameter_services=False,
            parameter_overrides=[
                rclpy.parameter.Parameter("start_type_description_service", value=False)])
        sub = self.io.create_subscription
        self.sub_fold = sub(Float64, topic["fold_angle"], self._on_fold,
                            qos_profile_sensor_data, callback_group=self._g_io)
        self.sub_air = sub(Float64, topic["airspeed"], self._on_airspeed,
                           qos_profile_sensor_data, callback_group=self._g_io)
        self.sub_cmd = sub(Float64, topic["fold_angle_command"], self._on_command,
                           qos_profile_sensor_data, callback_group=self._g_io)
        self.sub_joints = None
        if topic["joint_states"]:
            self.sub_joints = sub(JointState, topic["joint_states"], self._on_joints,
                                  qos_profile_sensor_data, callback_group=self._g_io)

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
            raise ValueError(f"recording.enabled = true: {self.recording_error}")
        self.exact = ExactWorker(self._exact_state_cb, self._exact_flutter_cb,
                                 rate=p("exact_rate") or 1.0)
        self._exact_on = p("exact_rate") > 0
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._applied)
        self._start_envelope(reason="start-up")
        self.get_logger().info(
            f"foldwing_monitor {PACKAGE_VERSION}: wing {p('wing')!r}, model {p('aero_model')}, "
            f"inputs {self.sub_fold.topic_name}, {self.sub_air.topic_name}, "
            f"{self.sub_cmd.topic_name}" + (f", {self.sub_joints.topic_name}"
                                             if self.sub_joints else "") +
            f"; envelope {self.logic.requested_key[:12]} being loaded or built: the level "
            f"is STALE until it is ready")

    # ------------------------------------------------------------------ parameters
    def _input_topic(self, name: str) -> str:
        """The fully qualified, remapped name of input ``name`` (parameter
        ``topics.<name>``; '' = off); ValueError naming the parameter if invalid."""
        value = self._p(f"topics.{name}")
        if name == "joint_states" and value == "":
            return ""
        try:
            return self.resolve_topic_name(value)
        except Exception as exc:                       # rclpy's RCLError
            why = str(exc).replace("failed to resolve name: ", "").split(", at /")[0]
            raise ValueError(f"topics.{name} = {short(value)} is not a valid topic name: "
                             f"{why}") from None

    def _declare(self) -> None:
        for name, (default, desc, rng, ro) in PARAMETERS.items():
            kw = {}
            if rng is not None:
                kw["floating_point_range" if isinstance(rng[0], FloatingPointRange)
                   else "integer_range"] = rng
            ptype = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
                     float: ParameterType.PARAMETER_DOUBLE,
                     str: ParameterType.PARAMETER_STRING}[type(default)]
            try:
                self.declare_parameter(name, default, ParameterDescriptor(
                    name=name, type=ptype, description=desc, read_only=ro,
                    dynamic_typing=True, **kw))
            except (rclpy.exceptions.ParameterException, TypeError) as exc:
                over = getattr(self, "_parameter_overrides", {}).get(name)
                got = f" = {short(over.value)}" if over is not None else ""
                raise ValueError(f"{name}{got} is invalid: it must be {allowed(name)}"
                                 ) from exc
        for name in PARAMETERS:                 # wrong types pass declare (dynamic typing)
            why = check_parameter(name, self._p(name))
            if why:
                raise ValueError(why)
        res = self._validate([self.get_parameter(n) for n in PARAMETERS])
        if not res.successful:
            raise ValueError(res.reason)
        # overrides (-p, --params-file) of names nobody declared: rclpy keeps them unused
        for name in getattr(self, "_parameter_overrides", {}):
            if not self.has_parameter(name):
                raise ValueError(unknown_parameter(name))

    def _p(self, name: str):
        return self.get_parameter(name).value

    def _settings(self, overrides: Optional[dict] = None) -> Settings:
        vals = {n: self._p(n) for n in SETTINGS_PARAMS}
        vals.update(overrides or {})
        return Settings(**{k: float(v) for k, v in vals.items()})

    def _validate(self, params) -> SetParametersResult:
        """Types, ranges and cross-field checks; reject with a reason that names the
        parameter and what it accepts (the old value is kept)."""
        new = {p.name: p.value for p in params}
        for name, value in new.items():
            if name not in PARAMETERS and not self.has_parameter(name):
                return SetParametersResult(successful=False, reason=unknown_parameter(name))
            why = check_parameter(name, value)
            if why:
                return SetParametersResult(successful=False, reason=why)
        try:
            if SETTINGS_PARAMS and any(n in new for n in SETTINGS_PARAMS):
                self._settings({k: v for k, v in new.items() if k in SETTINGS_PARAMS}).validate()
            if "aero_model" in new and new["aero_model"] not in MODELS:
                raise ValueError(f"aero_model = {short(new['aero_model'])} is unknown; allowed: "
                                 f"{', '.join(MODELS)}")
            if "wing" in new:
                load_wing(new["wing"])
            g = {"fold_step_deg": new.get("envelope.fold_step_deg", self._p("envelope.fold_step_deg")),
                 "u_max": new.get("envelope.u_max", self._p("envelope.u_max")),
                 "du": new.get("envelope.speed_step", self._p("envelope.speed_step")),
                 "n_modes": new.get("n_modes", self._p("n_modes"))}
            try:
                Grid(**g)
            except ValueError as exc:
                msg = str(exc)
                for core_name, full in _GRID_NAMES:
                    msg = msg.replace(f"{core_name} =", f"{full} =").replace(f"{core_name}]",
                                                                             f"{full}]")
                raise ValueError(msg) from None
            rec = self.recorder if hasattr(self, "recorder") else None
            recording = rec is not None and rec.active
            if "recording.directory" in new:
                why = directory_problem(new["recording.directory"])
                if why:
                    raise ValueError(why)
                if recording and new["recording.directory"] != self._p("recording.directory"):
                    raise ValueError(f"recording.directory cannot change while recording to "
                                     f"{rec.path}: stop recording first")
            if new.get("recording.enabled") is True and getattr(self, "exact", None) \
                    is not None and not recording:
                # start it here, last: the value is refused unless the node records
                if not self._start_recording(
                        new.get("recording.directory", self._p("recording.directory")),
                        new.get("recording.flush_period", self._p("recording.flush_period"))):
                    raise ValueError(f"recording.enabled = true refused: "
                                     f"{self.recording_error}")
        except (ValueError, TypeError) as exc:
            why = " ".join(str(exc).split())               # one line, of bounded length
            return SetParametersResult(successful=False, reason=why if len(why) <= 400
                                       else why[:399] + "…")
        return SetParametersResult(successful=True)

    def _applied(self, params) -> None:
        names = {p.name for p in params}
        if "use_sim_time" in names:
            self._sim_time = bool(self.get_parameter("use_sim_time").value)
        if names & set(SETTINGS_PARAMS):
            with self._lock:
                self.logic.settings = self._settings()
                self._publish_config()
        if "fold_joint" in names:
            with self._lock:
                self.logic.fold_joint = self._p("fold_joint")
                self._publish_config()
        if "publish_rate" in names:
            self._timer.cancel()
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(1.0 / self._p("publish_rate"), self._on_timer,
                                            callback_group=self._g_in)
        if "latency_budget_ms" in names:
            self._budget_ns = self._latency_budget_ns()
        if "exact_rate" in names:
            r = self._p("exact_rate")
            self._exact_on = r > 0
            self.exact.rate = r or 1.0
        if names & set(ENVELOPE_PARAMS):
            self._start_envelope(reason="parameter change")
        if "recording.flush_period" in names and self.recorder is not None:
            self.recorder.flush_period = float(self._p("recording.flush_period"))
            self.recorder.poll_period = min(self.recorder.poll_period,
                                            self.recorder.flush_period)
        # recording.enabled := true started the recording in _validate (or was refused)
        if "recording.enabled" in names and not self._p("recording.enabled"):
            self._stop_recording()

    # ------------------------------------------------------------------ envelope
    def _grid(self) -> Grid:
        return Grid(float(self._p("envelope.fold_step_deg")), float(self._p("envelope.u_max")),
                    float(self._p("envelope.speed_step")), int(self._p("n_modes")))

    def _envelope_label(self, spec: str, aero: str, grid: Grid) -> str:
        return (f"{spec}, {aero}, ψ step {grid.fold_step_deg:g}°, U ≤ {grid.u_max:g} m/s "
                f"step {grid.du:g}, {grid.n_modes} modes")

    def _start_envelope(self, reason: str) -> None:
        """Request the envelope of the current parameters: loaded or built in a thread,
        the current envelope (if any) keeps serving, flagged, until it is ready.

        Each request has a generation (:meth:`MonitorLogic.request_envelope`); its
        result is installed only if it answers the latest request, so an earlier
        request that finishes later (a cached load after an uncached build was asked
        for) is dropped, and never passes for the envelope now requested."""
        spec = self._p("wing")
        aero = self._p("aero_model")
        grid = self._grid()
        cache_dir = self._p("envelope.cache_dir") or default_cache_dir()
        use_cache = bool(self._p("envelope.use_cache"))
        workers = int(self._p("envelope.workers"))
        label = self._envelope_label(spec, aero, grid)
        try:            # the key now, so that the level compares against it from now on
            wing = load_wing(spec)
            key, _ = envelope_key(wing, aero, grid)
        except ValueError as exc:                  # the wing file changed since validation
            wing, key = None, f"unloadable:{spec}"
            failure = " ".join(f"error: {exc}".split())
        with self._lock:
            gen = self.logic.request_envelope(key, label)
            serving = self.logic.envelope is not None
            if wing is None:
                self.logic.envelope_failed(gen, failure)
            self._publish_config()
        with self._build_lock:
            old, self._build = self._build, None
        if old is not None:
            old.cancel()
        if wing is None:
            self.get_logger().error(f"envelope failed: {failure}")
            return
        if serving:
            # a rebuild while an envelope serves: leave a core to the node, and
            # yield to it at once (SCHED_IDLE), so inputs and ~/check keep their
            # latency (a first build takes all cores at nice +10)
            workers = max(1, min(workers, (os.cpu_count() or 2) - 1))

        def current() -> bool:
            return gen == self.logic.generation and not self._closing

        def run():
            t0 = time.monotonic()
            try:
                env = load_cached(cache_dir, key) if use_cache else None
                source = "cache"
                if env is None:
                    if not current():
                        return
                    self.get_logger().info(
                        f"envelope {key[:12]} being built ({reason}): {len(grid.psi)} fold "
                        f"angles x {len(grid.speeds)} speeds x {grid.n_modes} modes on "
                        f"{workers} processes")
                    build = start_build(wing, aero, grid, workers, idle=serving)
                    with self._build_lock:
                        if not current():
                            build.cancel()
                            return
                        self._build = build
                    try:
                        env = build.result()
                    finally:
                        with self._build_lock:
                            if self._build is build:
                                self._build = None
                    source = f"built in {env.build_seconds:.1f} s"
                    if use_cache:
                        try:
                            save_cached(cache_dir, env)
                        except OSError as exc:
                            self.get_logger().warning(f"envelope cache not written: {exc}")
                if current():
                    self._mail_env.put(gen, (env, {"wing": spec, "aero_model": aero,
                                                   "source": source, "label": label,
                                                   "seconds": time.monotonic() - t0}))
            except Exception as exc:                       # reported, never fatal
                if not current():
                    return
                msg = " ".join(f"error: {type(exc).__name__}: {exc}".split())
                self.get_logger().error(f"envelope failed: {msg}")
                with self._lock:
                    if self.logic.envelope_failed(gen, msg):
                        self._publish_config()
        threading.Thread(target=run, name="foldwing-envelope", daemon=True).start()

    def _take_envelope(self) -> None:
        mail = self._mail_env.take()
        if mail is None:
            with self._build_lock:
                b = self._build
            if b is not None:
                done, total = b.progress
                st = self.logic.envelope_state
                if st.startswith(("building", "rebuilding")):
                    self.logic.envelope_state = f"{st.split()[0]} {done}/{total}"
            return
        gen, (env, info) = mail
        if not self.logic.install_envelope(env, gen, info["label"]):
            return                  # superseded by a newer request: its result comes later
        self._env_spec = info
        self.exact.set_envelope(env)
        self.get_logger().info(
            f"envelope {env.key[:12]} ready ({info['source']}; {info['seconds']:.2f} s): "
            f"{info['wing']}, {info['aero_model']}, U_crit {float(env.critical_speed.min()):.3f}"
            f" … {float(env.critical_speed.max()):.3f} m/s over ψ = 0 … 90°")
        self._publish_envelope(env)
        self._publish_config()

    # ------------------------------------------------------------------ time, recording
    def _clock_ns(self) -> int:
        """The node's clock, ns.  Without ``use_sim_time`` that is the system clock, read
        directly: rclpy's ``Clock.now()`` builds a Time object, 10-100 µs on the input
        path with cold caches."""
        if self._sim_time:
            return self.get_clock().now().nanoseconds
        return time.time_ns()

    def _now(self) -> int:
        """Receive/evaluation time, ns, strictly increasing (replay aligns on it)."""
        with self._t_lock:
            t = self._clock_ns()
            if t <= self._last_t:
                t = self._last_t + 1
            self._last_t = t
            return t

    def _latency_budget_ns(self) -> int:
        return int(round(float(self._p("latency_budget_ms")) * 1e6))

    def _record(self, topic: str, type_name: str, msg, t: int) -> None:
        rec = self.recorder
        if rec is not None and rec.active:
            rec.write(topic, type_name, msg, t)      # serialized on the recorder's thread

    def _publish(self, pub, msg, t: int, later: Optional[list] = None) -> None:
        """Record ``msg`` at ``t`` (in order, under the lock) and send it: now, or once
        the lock is released, from the list ``later``."""
        if later is None:
            self._send(pub, msg, t)
        else:
            later.append((pub, msg, t))
        self._record(pub.topic_name, T.TYPE_OF[type(msg)], msg, t)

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

    def _metadata(self) -> dict:
        p = self._p
        wing_fields = {}
        try:
            wing_fields = wing_key(load_wing(p("wing")))
        except ValueError:
            pass
        env = self.logic.envelope
        return {"foldwing": {
            "package": "foldwing_ros", "package_version": PACKAGE_VERSION,
            "core_version": foldwing_core.__version__, "node": self.get_fully_qualified_name(),
            "wing": p("wing"), "wing_fields": json.dumps(wing_fields),
            "aero_model": p("aero_model"), "grid": json.dumps(self._grid().__dict__),
            "envelope_key": env.key if env is not None else "",
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "config": json.dumps(self._config_dict()),
        }}

    def _start_recording(self, directory: Optional[str] = None,
                         flush_period: Optional[float] = None) -> str:
        """Start a session file (in ``directory``, default the parameter's); its path,
        or '' with :attr:`recording_error` set."""
        with self._lock:
            return self._start_recording_locked(
                self._p("recording.directory") if directory is None else directory,
                self._p("recording.flush_period") if flush_period is None else flush_period)

    def _start_recording_locked(self, directory: str, flush_period: float) -> str:
        if self.recorder is not None and self.recorder.active:
            return self.recorder.path
        why = directory_problem(directory)
        if why:
            self.recording_error = f"recording not started: {why}"
            return ""
        try:
            path = session_filename(os.path.expanduser(str(directory)))
            rec = Recorder(path, self._metadata(), float(flush_period), serialize=_cdr)
        except OSError as exc:
            self.recording_error = f"recording not started: {exc}"
            return ""
        for pub in self._latched:
            rel = pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE
            rec.set_qos(pub.topic_name, qos_yaml(rel, True, 1))
        self.recording_error = ""
        self.recorder = rec
        self.recorded_files.append(path)
        self.get_logger().info(f"recording session to {path}")
        # latched state first, so a replay (or a late ros2 bag play) starts from it
        t = self._now()
        cfg = self._config_msg(with_snapshot=True)
        self._record(self.pub_config.topic_name, "std_msgs/msg/String", cfg, t)
        env = self.logic.envelope
        if env is not None:
            self._record(self.pub_envelope.topic_name, "std_msgs/msg/Float64MultiArray",
                         T.envelope_msg(env), t)
        return path

    def _stop_recording(self) -> str:
        with self._lock:
            rec, self.recorder = self.recorder, None
        if rec is None:
            return ""
        rec.close()
        if rec.error:
            self.recording_error = rec.error
        self.get_logger().info(f"recording stopped: {rec.path} ({rec.stats.written} messages)")
        return rec.path

    # ------------------------------------------------------------------ inputs
    def _count_drops(self, topic: str, info) -> None:
        try:
            n = int(info["publication_sequence_number"])
        except (KeyError, TypeError, ValueError):
            return
        gap = self._gaps.setdefault(topic, SequenceGaps()).add(n)
        if gap:
            self.dropped[topic] = self.dropped.get(topic, 0) + gap

    def _state_input(self, t: int, info) -> None:
        """An input that changed the state has been applied: publish now, or, when the
        input loop defers (:attr:`defer_outputs`), once after every input it took in
        this round (:meth:`flush_inputs`)."""
        self._pending.append(info)
        if not self.defer_outputs:
            self._flush_locked()

    @_guarded
    def flush_inputs(self) -> None:
        """Evaluate and publish once for the inputs applied since the last flush.

        A fold angle and an airspeed sent together arrive together; evaluating and
        publishing after each would make the second wait for the first one's three
        publishes (0.3–0.5 ms, docs/performance.md), for a state nobody asked about."""
        with self._lock:
            if self._pending:
                self._flush_locked()

    def _flush_locked(self) -> None:
        t = self._now()
        st = self.logic.evaluate(t)
        self._publish(self.pub_damping, Float64(data=float(st.damping_margin)), t)
        self._publish(self.pub_flutter, Float64(data=float(st.flutter_speed)), t)
        self._publish(self.pub_margin, Float64(data=float(st.speed_margin)), t)
        now = time.time_ns()                      # inputs written by DDS → margins published
        for info in self._pending:
            try:
                src = int(info["source_timestamp"])
                rcv = int(info.get("received_timestamp") or 0)
            except (KeyError, TypeError, ValueError):
                continue
            lat = now - src
            self._latency.append(lat)
            self._delivery.append(rcv - src if rcv > 0 else -1)
            self._lat_total += 1
            if lat > self._budget_ns:
                self._lat_over += 1
        self._pending.clear()
        if st.warning != self._last_warning:
            self._publish(self.pub_warning, Bool(data=st.warning), t)
            self._last_warning = st.warning
        if self._exact_on and math.isfinite(st.fold_angle) and math.isfinite(st.airspeed):
            self.exact.request(st.fold_angle, st.airspeed)
        self._note_level(st)

    @_guarded
    def _on_fold(self, msg: Float64, info) -> None:
        with self._lock:
            t = self._now()
            self._count_drops("fold_angle", info)
            self._record(self.sub_fold.topic_name, "std_msgs/msg/Float64", msg, t)
            self.logic.on_fold_angle(msg.data, t)
            self._state_input(t, info)

    @_guarded
    def _on_airspeed(self, msg: Float64, info) -> None:
        with self._lock:
            t = self._now()
            self._count_drops("airspeed", info)
            self._record(self.sub_air.topic_name, "std_msgs/msg/Float64", msg, t)
            self.logic.on_airspeed(msg.data, t)
            self._state_input(t, info)

    @_guarded
    def _on_joints(self, msg: JointState, info) -> None:
        with self._lock:
            t = self._now()
            self._count_drops("joint_states", info)
            self._record(self.sub_joints.topic_name, "sensor_msgs/msg/JointState", msg, t)
            self.logic.on_joint_state(msg.name, msg.position, t)
            self._state_input(t, info)

    @_guarded
    def _on_command(self, msg: Float64, info) -> None:
        with self._lock:
            t = self._now()
            self._count_drops("fold_angle_command", info)
            self._record(self.sub_cmd.topic_name, "std_msgs/msg/Float64", msg, t)
            self.logic.on_command(msg.data, t)
            st = self.logic.evaluate(t)
            self._publish_prediction(st, t)

    # ------------------------------------------------------------------ exact results
    def _exact_state_cb(self, res: ExactState, key: str) -> None:
        with self._mail_lock:
            self._mail_exact.append(("state", res, key))

    def _exact_flutter_cb(self, res: ExactFlutter, key: str) -> None:
        with self._mail_lock:
            self._mail_exact.append(("flutter", res, key))

    def _take_exact(self, t: int, later: Optional[list] = None) -> None:
        with self._mail_lock:
            mail, self._mail_exact = self._mail_exact, []
        env = self.logic.envelope
        for kind, res, key in mail:
            if env is None or key != env.key:
                continue
            if kind == "state":
                self.logic.on_exact(res, t)
                self._publish(self.pub_exact_state, T.exact_state_msg(res), t, later)
            else:
                self.logic.on_exact_flutter(res, t)
                self._publish(self.pub_exact_flutter, T.exact_flutter_msg(res), t, later)

    # ------------------------------------------------------------------ timer
    def _latency_values(self) -> dict:
        """p50/p99/max (nearest rank) of the last 2000 input latencies, ms, and of their
        two shares: DDS delivery (source timestamp → reception here) and the node's own
        (reception → margins published); and the counts since start-up of inputs timed
        and of those over ``latency_budget_ms``.  The deques are copied under the lock (they
        must stay aligned; 2 × 2000 ints, some µs) and the rest computed outside it (the
        inputs wait on it), with partitions, not sorts."""
        with self._lock:
            lat, dlv = list(self._latency), list(self._delivery)
            out = {"input_latency_total": str(self._lat_total),
                   "input_latency_over_budget": str(self._lat_over)}
        if not lat:
            return out
        lat, dlv = np.array(lat, dtype=np.int64), np.array(dlv, dtype=np.int64)

        def put(name, x, with_max=False):
            k50, k99 = (len(x) - 1) // 2, int(math.ceil(0.99 * len(x))) - 1
            part = np.partition(x, (k50, k99))
            out[f"{name}.p50"] = f"{part[k50] * 1e-6:.3f}"
            out[f"{name}.p99"] = f"{part[k99] * 1e-6:.3f}"
            if with_max:
                out[f"{name}.max"] = f"{x.max() * 1e-6:.3f}"
        put("input_latency_ms", lat, with_max=True)
        out["input_latency_samples"] = str(len(lat))
        known = dlv >= 0
        if known.any():
            put("input_delivery_ms", dlv[known])
            put("input_in_node_ms", lat[known] - dlv[known])
        return out

    def _recording_key(self) -> tuple:
        rec = self.recorder
        return (self.recording_error or (rec.error if rec is not None else "") or "",
                rec.path if rec is not None and rec.active else "")

    @_guarded
    def _on_timer(self) -> None:
        if self._closing:
            return
        # The inputs wait on the lock, and each publish to a matched reader takes about
        # 0.1 ms here (docs/performance.md).  Under the lock: the logic and the recording
        # (in order).  The DDS publishes after it: ~/modes, ~/exact/*, ~/flutter_warning
        # and ~/predicted/* (unless the input thread has published a newer one since),
        # and /diagnostics (the costly one, about 60 key-values, at diagnostics_rate or
        # at once on a change of level or recording status).
        now = time.monotonic()
        periodic = now >= self._next_diag
        lat = self._latency_values() if periodic else None
        later: list = []
        with self._lock:
            self._take_envelope()
            t = self._now()
            self._take_exact(t, later)
            t = self._now()
            st = self.logic.evaluate(t)
            self._publish(self.pub_warning, Bool(data=st.warning), t, later)
            self._last_warning = st.warning
            self._publish(self.pub_modes, T.modes_msg(st), t, later)
            self._publish_prediction(st, t, later)
            key = (st.level,) + self._recording_key()
            if periodic or key != self._diag_key:
                if lat is None:
                    lat = self._latency_values()
                self._publish(self.pub_diag, self._diagnostics(st, self.logic.counts(), t, lat),
                              t, later)
                self._diag_key = (st.level,) + self._recording_key()
                self._next_diag = now + 1.0 / float(self._p("diagnostics_rate"))
        for item in later:
            self._send(*item)
        rec = self.recorder
        if rec is not None and rec.error:
            # the recorder stopped by itself (disk full, write error): so does the parameter
            self._stop_recording()
            self.set_parameters([rclpy.parameter.Parameter("recording.enabled", value=False)])
        self._note_level(st)
        period = float(self._p("log_period"))
        if period > 0 and time.monotonic() - self._last_log >= period:
            self._last_log = time.monotonic()
            self._log_status(st)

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

    def _log_status(self, st: Status) -> None:
        """The status line at the severity its level means: OK info, WARN warning,
        ERROR error, STALE warning (info while starting: no envelope or input yet)."""
        log = self.get_logger()
        if st.level == OK or (st.level == STALE and st.starting):
            log.info(self._status_line(st))
        elif st.level == ERROR:
            log.error(self._status_line(st))
        else:
            log.warning(self._status_line(st))

    def _note_level(self, st: Status) -> None:
        if st.level != self._last_level:
            self._last_level = st.level
            self._log_status(st)

    @staticmethod
    def _status_line(st: Status) -> str:
        def f(x, fmt):
            if not math.isfinite(x):
                return "  n/a"
            text = format(x, fmt)
            return text if len(text) <= 10 else format(x, ".4g")     # 1e300: not 301 digits
        return (f"[{st.level_name:5s}] ψ={f(math.degrees(st.fold_angle), '5.1f')}° "
                f"U={f(st.airspeed, '6.2f')} m/s  U_crit={f(st.critical_speed, '6.2f')} m/s  "
                f"speed margin={f(st.speed_margin, '+.3f')}  ζ_min={f(st.damping_margin, '+.4f')}"
                f"  warning={'YES' if st.warning else 'no '}  {st.reason}")

    # ------------------------------------------------------------------ messages
    def _config_dict(self, with_snapshot: bool = False) -> dict:
        """The ~/config document: what the logic runs with (replay rebuilds it from this)."""
        env = self.logic.envelope
        s = self.logic.settings
        d = {"package_version": PACKAGE_VERSION, "core_version": foldwing_core.__version__,
             "node": self.get_fully_qualified_name(),
             "wing": self._p("wing"), "aero_model": self._p("aero_model"),
             "grid": self._grid().__dict__,
             "settings": dict(s.__dict__), "fold_joint": self.logic.fold_joint,
             "topics": {"fold_angle": self.sub_fold.topic_name,
                        "airspeed": self.sub_air.topic_name,
                        "fold_angle_command": self.sub_cmd.topic_name,
                        "joint_states": self.sub_joints.topic_name if self.sub_joints else ""},
             "envelope_key": env.key if env is not None else "",
             "envelope_doc": env.doc if env is not None else None,
             "envelope_state": self.logic.envelope_state,
             "envelope_stale": self.logic.envelope_stale,
             "envelope_requested": self.logic.requested_key}
        if with_snapshot:
            d["snapshot"] = snapshot(self.logic)
        return d

    def _config_msg(self, with_snapshot: bool = False) -> String:
        return String(data=json.dumps(self._config_dict(with_snapshot), sort_keys=True))

    def _publish_config(self) -> None:
        with self._lock:
            self._publish(self.pub_config, self._config_msg(), self._now())

    def _publish_envelope(self, env: Envelope) -> None:
        self._publish(self.pub_envelope, T.envelope_msg(env), self._now())

    def _diagnostics(self, st: Status, counts: dict, t: int,
                     latency: Optional[dict] = None) -> DiagnosticArray:
        fqn = self.get_fully_qualified_name()      # as diagnostic_updater names statuses
        arr = DiagnosticArray()
        arr.header.stamp.sec, arr.header.stamp.nanosec = divmod(t, 1_000_000_000)
        kv = T.status_values(st)
        kv.update({"wing": str(self._p("wing")), "aero_model": str(self._p("aero_model")),
                   "envelope_state": self.logic.envelope_state})
        kv.update({k: str(v) for k, v in counts.items()})
        kv.update(self._latency_values() if latency is None else latency)
        kv["internal_errors"] = str(self.internal_errors)
        if self.last_internal_error:
            kv["last_internal_error"] = self.last_internal_error
        for topic in ("fold_angle", "airspeed", "fold_angle_command", "joint_states"):
            kv[f"{topic}.dropped"] = str(self.dropped.get(topic, 0))
        main = DiagnosticStatus(level=bytes([st.level]), name=f"{fqn}: flutter",
                                message=st.reason, hardware_id=str(self._p("wing")),
                                values=[KeyValue(key=k, value=v) for k, v in kv.items()])
        rec = self.recorder
        if rec is not None and rec.error and not self.recording_error:
            self.recording_error = rec.error
            self.get_logger().error(f"{rec.error}; monitoring continues")
        if self.recording_error:
            rlevel, rmsg = ERROR, self.recording_error
        elif rec is not None and rec.active:
            rlevel, rmsg = OK, f"recording to {rec.path}"
        else:
            rlevel, rmsg = OK, "not recording"
        rvals = {"file": rec.path if rec is not None else "", "error": self.recording_error}
        if rec is not None:
            rvals.update({"messages_written": str(rec.stats.written),
                          "messages_dropped": str(rec.stats.dropped),
                          "bytes": str(rec.stats.bytes)})
        recd = DiagnosticStatus(level=bytes([rlevel]), name=f"{fqn}: recording",
                                message=rmsg, hardware_id=str(self._p("wing")),
                                values=[KeyValue(key=k, value=str(v)) for k, v in rvals.items()])
        ex = self.exact
        elevel = WARN if ex.errors and ex.last_error else OK
        exd = DiagnosticStatus(
            level=bytes([elevel]), name=f"{fqn}: exact solver",
            message=ex.last_error or ("running" if self._exact_on else "off"),
            hardware_id=str(self._p("wing")),
            values=[KeyValue(key=k, value=str(v)) for k, v in {
                "computed": ex.computed, "errors": ex.errors, "restarts": ex.restarts,
                "last_seconds": ex.last_seconds, "rate_hz": self._p("exact_rate")}.items()])
        arr.status = [main, recd, exd]
        return arr

    # ------------------------------------------------------------------ services
    @_guarded
    def _srv_check(self, request, response):
        with self._lock:
            t = max(self._clock_ns(), self._last_t)
            st = self.logic.evaluate(t, commit=False)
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
            rec = self.recorder
            response.success = bool(res.successful and rec is not None and rec.active)
            response.message = rec.path if response.success else (res.reason or
                                                                   self.recording_error)
        else:
            path = self._stop_recording()
            self.set_parameters([rclpy.parameter.Parameter("recording.enabled", value=False)])
            response.success = True
            response.message = path if path else "was not recording"
            if self.recording_error and path:
                response.message = f"{path} ({self.recording_error})"
        return response

    @_guarded
    def _srv_reload(self, request, response):
        try:
            wing = load_wing(self._p("wing"))
            key, _ = envelope_key(wing, self._p("aero_model"), self._grid())
        except ValueError as exc:
            response.success, response.message = False, str(exc)
            return response
        self._start_envelope(reason="~/reload")
        response.success = True
        response.message = f"loading envelope {key[:12]} (old one serves, flagged, until ready)"
        return response

    # ------------------------------------------------------------------ shutdown
    def close(self) -> None:
        """Stop workers, finish the recording (idempotent)."""
        if self._closing:
            return
        self._closing = True
        with self._build_lock:
            build, self._build = self._build, None
        if build is not None:
            build.cancel()
        self.exact.stop()
        self._stop_recording()


class InputLoop:
    """Spins the subscriptions of the input node with one wait set, reused, and takes
    up to ``batch`` messages per subscription per wake-up, round robin.

    rclpy's executors rebuild a wait set over every entity and wrap each message in
    a Task for every message they take: that was about half of the node's cost per
    input (py-spy, docs/performance.md).  The input node has subscriptions only (no
    services, timers, or QoS events that can fire: its best-effort volatile readers
    match any publisher), so nothing else needs spinning.  ``FOLDWING_INPUT_LOOP=
    executor`` uses a SingleThreadedExecutor instead.

    ``after_round`` is called after each round that took a message (at most one per
    subscription): the monitor publishes there, once for all of them.
    """

    def __init__(self, node, batch: int = 5, after_round=None):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        self._rclpy = _rclpy
        self.node = node
        self.batch = batch
        self.after_round = after_round or (lambda: None)
        self._guard = _rclpy.GuardCondition(node.context.handle)

    def wake(self) -> None:
        self._guard.trigger_guard_condition()

    def spin(self, stop_event: threading.Event) -> None:
        import contextlib
        subs = list(self.node.subscriptions)
        ctx = self.node.context
        with contextlib.ExitStack() as keep:       # the handles stay valid while we wait
            handles = [s.handle for s in subs]
            for h in handles:
                keep.enter_context(h)
            keep.enter_context(self._guard)
            keep.enter_context(ctx.handle)
            ws = self._rclpy.WaitSet(len(subs), 1, 0, 0, 0, 0, ctx.handle)
            todo = list(zip(subs, handles))
            while not stop_event.is_set() and ctx.ok():
                ws.clear_entities()
                for h in handles:
                    ws.add_subscription(h)
                ws.add_guard_condition(self._guard)
                ws.wait(100_000_000)
                ready = ws.get_ready_entities("subscription")
                if not ready:
                    continue
                # every round tries every subscription, not only those ready at the
                # wake-up: an airspeed sent just after its fold angle is usually in by
                # the time the fold angle is taken, and the two are published once
                for _ in range(self.batch):
                    took = False
                    for s, h in todo:
                        got = h.take_message(s.msg_type, s.raw)
                        if got is not None:
                            s.callback(*got)         # (msg, info); guarded callbacks
                            took = True
                    if not took:
                        break
                    self.after_round()


class MonitorRunner:
    """Spins a :class:`FlutterMonitor`: its input node with an :class:`InputLoop`
    (thread ``foldwing-io``) and the node itself (services, timer, parameters) on a
    single-threaded executor (thread ``foldwing-ctl``), so ``~/check`` answers while
    inputs flood in.  ``FOLDWING_EXECUTOR=multi`` uses a 4-thread MultiThreadedExecutor
    for the latter; ``FOLDWING_INPUT_LOOP=executor`` an executor for the inputs."""

    def __init__(self, node: "FlutterMonitor"):
        self.node = node
        self.stop_event = threading.Event()
        kind = os.environ.get("FOLDWING_EXECUTOR", "single")
        self.ctl = (MultiThreadedExecutor(num_threads=4, context=node.context) if kind == "multi"
                    else SingleThreadedExecutor(context=node.context))
        self.ctl.add_node(node)
        self.loop = None
        if os.environ.get("FOLDWING_INPUT_LOOP", "loop") == "executor":
            self.inp = SingleThreadedExecutor(context=node.context)
            self.inp.add_node(node.io)
            io_target = (self._spin, (self.inp,))
        else:
            self.inp = None
            self.loop = InputLoop(node.io, after_round=node.flush_inputs)
            node.defer_outputs = True
            io_target = (self._spin_loop, ())
        self.threads = [threading.Thread(target=io_target[0], args=io_target[1],
                                         name="foldwing-io", daemon=True),
                        threading.Thread(target=self._spin, args=(self.ctl,),
                                         name="foldwing-ctl", daemon=True)]

    def _spin(self, ex) -> None:
        while not self.stop_event.is_set() and self.node.context.ok():
            try:
                ex.spin_once(timeout_sec=0.1)
            except ExternalShutdownException:
                return

    def _spin_loop(self) -> None:
        try:
            self.loop.spin(self.stop_event)
        except Exception as exc:                  # context shut down under us: stop quietly
            if self.node.context.ok() and not self.stop_event.is_set():
                self.node.get_logger().error(f"input loop stopped: {type(exc).__name__}: {exc}")
                raise

    def start(self) -> "MonitorRunner":
        for t in self.threads:
            t.start()
        return self

    def alive(self) -> bool:
        return all(t.is_alive() for t in self.threads)

    def stop(self) -> list:
        """Stop spinning, close the node (finish the recording); returns the session files."""
        self.stop_event.set()
        if self.loop is not None:
            self.loop.wake()
        for t in self.threads:
            t.join(5.0)
        self.node.close()
        files = list(self.node.recorded_files)
        for ex in (self.inp, self.ctl):
            if ex is not None:
                ex.shutdown(timeout_sec=1.0)
        self.node.io.destroy_node()
        self.node.destroy_node()
        return files


def prioritise(priority: int, logger) -> bool:
    """Real-time (SCHED_FIFO) scheduling for every thread of this process as it is now:
    the input loop, the control executor, the DDS threads, the exact worker's thread.

    On a loaded machine the latency tail is the wait for a CPU, not the node's work
    (docs/performance.md).  SCHED_RESET_ON_FORK: whatever these threads start later,
    threads or processes (the solver children, the recorder), runs at normal priority,
    so the CPU-heavy solvers never run real-time.  False (and a warning) if not permitted.
    """
    policy = os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0)
    try:
        for tid in os.listdir("/proc/self/task"):
            os.sched_setscheduler(int(tid), policy, os.sched_param(int(priority)))
    except (OSError, AttributeError) as exc:
        logger.warning(f"thread_priority {priority} not applied ({exc}): running at normal "
                       f"priority; it needs CAP_SYS_NICE or an rtprio limit")
        return False
    logger.info(f"threads at SCHED_FIFO priority {priority}")
    return True


def _rcl_message(exc: Exception) -> str:
    """rcl's error text in one line, without its source locations."""
    if type(exc).__name__ == "UnknownROSArgsError":
        return f"unknown ROS arguments {exc}"
    text = " ".join(str(exc).split())
    for prefix in ("failed to initialize rcl: ", "Failed to parse ROS arguments: "):
        text = text.replace(prefix, "")
    return text.split(", at /")[0]


def main(argv: Optional[list] = None) -> int:
    """Entry point of ``ros2 run foldwing_ros monitor`` and ``python -m foldwing_ros.monitor``.

    SIGINT and SIGTERM shut down cleanly: workers stop, the session file is
    finished, and its path is printed (``session: PATH``)."""
    import multiprocessing
    if multiprocessing.parent_process() is not None:
        # the exact solver's child is spawned: it re-imports the main script, and one
        # that calls main() unguarded would start a second monitor in every child
        print("foldwing_monitor: main() called in a multiprocessing child; a script that "
              "starts the monitor needs `if __name__ == \"__main__\":`", file=sys.stderr,
              flush=True)
        return 2
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ["FOLDWING_NODE_CHILD"] = "1"    # spawned solvers ignore Ctrl-C (__init__.py)
    sys.setswitchinterval(2e-4)                # an input waits at most this for the GIL
    if hasattr(signal, "SIGXFSZ"):             # file-size limit: EFBIG instead of death
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    args = sys.argv if argv is None else argv
    try:
        # parsed first on their own: rcl_init would also log an ERROR line of its own
        rclpy.utilities.remove_ros_args(args)
        rclpy.init(args=args, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    except Exception as exc:          # RCLError, UnknownROSArgsError: a malformed --ros-args
        print(f"foldwing_monitor: invalid arguments: {_rcl_message(exc)}", file=sys.stderr,
              flush=True)
        return 2
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    runner = None
    files: list = []
    code = 0
    try:
        try:
            node = FlutterMonitor()
        except ValueError as exc:               # a bad parameter: one line, no traceback
            print(f"foldwing_monitor: invalid parameter: {exc}", file=sys.stderr, flush=True)
            return 2
        except rclpy.exceptions.NameValidationException as exc:    # a bad node name
            print(f"foldwing_monitor: invalid arguments: {_rcl_message(exc)}",
                  file=sys.stderr, flush=True)
            return 2
        # everything allocated so far (modules, rclpy, the node) lives as long as the
        # node: out of the collector's scans, which then see only new objects.  Here,
        # before any input: the collection takes 40-100 ms, under the GIL
        gc.collect()
        gc.freeze()
        runner = MonitorRunner(node).start()
        if node.get_parameter("thread_priority").value:
            prioritise(node.get_parameter("thread_priority").value, node.get_logger())
        while not stop.wait(0.2):
            if not runner.alive():
                code = 1
                break
        runner.node.get_logger().info("shutting down")
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if runner is not None:
            files = runner.stop()
        if rclpy.ok():
            rclpy.shutdown()
        for f in files:
            print(f"session: {f}", flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
