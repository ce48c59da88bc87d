"""``sim_controller``: a scripted morphing-wing controller for demos and tests.

It publishes what a real controller would: the fold angle (``fold_angle``,
std_msgs/Float64, rad), the airspeed (``airspeed``, m/s), the fold it intends
to command one ``lead`` second ahead (``fold_angle_command``), and optionally
the hinge as ``joint_states`` (joint ``fold``).  The default script ``sweep``
(about 24 s; the duke wing, unsteady model) accelerates, sweeps the fold
toward 60° while speeding up to and past the flutter boundary there
(U_F(60°) ≈ 21.1 m/s), unfolds to 90° (U_F ≈ 44.9 m/s) which makes it safe
again, then accelerates toward and past that boundary.  It ends by itself.

Run: ``ros2 run foldwing_ros sim_controller`` or ``python -m foldwing_ros.sim_controller``;
parameters ``rate`` (Hz), ``time_scale`` (>1 = slower), ``script``,
``publish_joint_states``, ``reliable`` (QoS of its publishers), ``lead`` (s).
"""
from __future__ import annotations

import math
import signal
import sys
import threading
import time
from typing import Optional

import numpy as np

__all__ = ["SCRIPTS", "state_at", "SimController", "main"]

#: name → knots (t s, fold angle deg, airspeed m/s); linear between knots
SCRIPTS = {
    "sweep": [
        (0.0, 0.0, 0.0),
        (3.0, 0.0, 14.0),      # take-off roll: flat wing, well below U_F(0°) ≈ 29.3 m/s
        (6.0, 20.0, 17.0),
        (11.0, 60.0, 22.0),    # fold toward 60° while accelerating: past U_F(60°) ≈ 21.1 m/s
        (13.0, 60.0, 22.0),
        (16.0, 90.0, 22.0),    # unfold to 90°: U_F ≈ 44.9 m/s, safe again
        (22.0, 90.0, 46.0),    # accelerate toward and past U_F(90°)
        (24.0, 90.0, 30.0),    # slow down: back inside the envelope
    ],
    "short": [                  # ~6 s, for tests
        (0.0, 30.0, 10.0),
        (2.0, 30.0, 20.0),
        (4.0, 30.0, 26.0),     # past U_F(30°) ≈ 24.8 m/s
        (6.0, 30.0, 12.0),
    ],
}


def state_at(script, t: float) -> tuple[float, float]:
    """(fold angle rad, airspeed m/s) at time t (s) of a script."""
    ts = np.array([k[0] for k in script])
    fold = float(np.interp(t, ts, [k[1] for k in script]))
    speed = float(np.interp(t, ts, [k[2] for k in script]))
    return math.radians(fold), speed


def duration(script) -> float:
    return float(script[-1][0])


class SimController:
    """The node (created lazily so :func:`state_at` needs no rclpy)."""

    def __init__(self):
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64

        self.node = Node("sim_controller")
        n = self.node
        n.declare_parameter("rate", 50.0)
        n.declare_parameter("time_scale", 1.0)
        n.declare_parameter("script", "sweep")
        n.declare_parameter("publish_joint_states", False)
        n.declare_parameter("reliable", True)
        n.declare_parameter("lead", 1.0)
        n.declare_parameter("print_period", 1.0)
        n.declare_parameter("wait_for_monitor", 10.0)
        n.declare_parameter("wait_for_envelope", 0.0)
        n.declare_parameter("monitor", "/foldwing_monitor")
        self.rate = float(n.get_parameter("rate").value)
        self.scale = float(n.get_parameter("time_scale").value)
        name = n.get_parameter("script").value
        if name not in SCRIPTS:
            raise ValueError(f"script = {name!r} is unknown; allowed: {sorted(SCRIPTS)}")
        self.script = SCRIPTS[name]
        self.lead = float(n.get_parameter("lead").value)
        self.print_period = float(n.get_parameter("print_period").value)
        qos = (QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
               if n.get_parameter("reliable").value else qos_profile_sensor_data)
        self.Float64, self.JointState = Float64, JointState
        self.pub_fold = n.create_publisher(Float64, "fold_angle", qos)
        self.pub_air = n.create_publisher(Float64, "airspeed", qos)
        self.pub_cmd = n.create_publisher(Float64, "fold_angle_command", qos)
        self.pub_js = (n.create_publisher(JointState, "joint_states", qos)
                       if n.get_parameter("publish_joint_states").value else None)
        self.total = duration(self.script) * self.scale
        self.sent = 0

    def wait_for_envelope(self, timeout: float) -> bool:
        """Wait (up to ``timeout`` s) for the monitor's latched ``envelope``: the
        script then starts when the monitor can judge it."""
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64MultiArray
        got = []
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        topic = self.node.get_parameter("monitor").value.rstrip("/") + "/envelope"
        sub = self.node.create_subscription(Float64MultiArray, topic, got.append, qos)
        ex = SingleThreadedExecutor()
        ex.add_node(self.node)
        t0 = time.monotonic()
        last = 0.0
        while not got and time.monotonic() - t0 < timeout:
            ex.spin_once(timeout_sec=0.2)
            if time.monotonic() - last > 10:
                last = time.monotonic()
                print(f"sim_controller: waiting for the monitor's envelope on {topic} "
                      f"({time.monotonic() - t0:.0f} s)", flush=True)
        ex.remove_node(self.node)
        self.node.destroy_subscription(sub)
        return bool(got)

    def wait_for_subscribers(self, timeout: float) -> bool:
        """Wait (up to ``timeout`` s) until something subscribes to both inputs, so
        discovery does not eat the start of the script."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            if (self.pub_fold.get_subscription_count() > 0
                    and self.pub_air.get_subscription_count() > 0):
                time.sleep(0.2)              # the match is seen by both sides
                return True
            time.sleep(0.05)
        return False

    def run(self, stop: threading.Event) -> None:
        """Publish the script in real time until it ends or ``stop`` is set."""
        import rclpy
        t0 = time.monotonic()
        period = 1.0 / self.rate
        next_print = 0.0
        k = 0
        while not stop.is_set() and rclpy.ok():
            now = time.monotonic() - t0
            if now > self.total:
                break
            ts = now / self.scale
            fold, speed = state_at(self.script, ts)
            cmd, _ = state_at(self.script, ts + self.lead)
            self.pub_fold.publish(self.Float64(data=fold))
            self.pub_air.publish(self.Float64(data=speed))
            if k % max(1, int(self.rate / 10)) == 0:
                self.pub_cmd.publish(self.Float64(data=cmd))
            if self.pub_js is not None:
                js = self.JointState(name=["fold"], position=[fold])
                js.header.stamp = self.node.get_clock().now().to_msg()
                self.pub_js.publish(js)
            self.sent += 1
            if self.print_period > 0 and now >= next_print:
                next_print += self.print_period
                print(f"sim_controller t={now:5.1f} s  fold={math.degrees(fold):5.1f}°  "
                      f"airspeed={speed:5.2f} m/s  command={math.degrees(cmd):5.1f}°", flush=True)
            k += 1
            stop.wait(max(0.0, t0 + k * period - time.monotonic()))


def main(argv: Optional[list] = None) -> int:
    import rclpy
    import rclpy.signals
    rclpy.init(args=sys.argv if argv is None else argv,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *a: stop.set())
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    sim = None
    try:
        sim = SimController()
        wait_env = float(sim.node.get_parameter("wait_for_envelope").value)
        if wait_env > 0 and not sim.wait_for_envelope(wait_env):
            print(f"sim_controller: no envelope from the monitor after {wait_env:g} s; "
                  f"starting anyway", flush=True)
        sim.wait_for_subscribers(float(sim.node.get_parameter("wait_for_monitor").value))
        sim.run(stop)
        print(f"sim_controller: script finished ({sim.sent} samples)", flush=True)
    finally:
        if sim is not None:
            sim.node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
