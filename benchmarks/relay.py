#!/usr/bin/env python3
"""The floor of the node-latency target: a bare rclpy relay, no foldwing in it.

    python benchmarks/relay.py      (started by bench_node.py --floor; SIGINT ends it)

It stands where the monitor stands (node ``foldwing_monitor``, the same input topics and
QoS, the same wait-set loop that takes every subscription per round) and for each round
of fold angle and airspeed publishes three Float64 on the monitor's margin topics,
reliable, as the monitor does.  It measures what the monitor measures: DDS source
timestamp → the three published, and its two shares as the monitor's diagnostics give
them (source → DDS reception here, reception → published).  On SIGINT it prints one
JSON line of percentiles, and of the count of inputs over 2 ms.

Whatever this costs on a machine, rclpy and Fast DDS cost the monitor too: the node's
own share of its latency is the difference.
"""
from __future__ import annotations

import contextlib
import json
import signal
import sys
import threading
import time

import numpy as np


def main() -> int:
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                           qos_profile_sensor_data)
    from std_msgs.msg import Float64

    sys.setswitchinterval(2e-4)                    # as the monitor
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node("foldwing_monitor")
    rel = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    pubs = [node.create_publisher(Float64, f"~/{t}", rel)
            for t in ("damping_margin", "flutter_speed", "speed_margin")]
    pending: list = []
    speed = [0.0]

    def on_fold(msg, info):
        pending.append((info["source_timestamp"], info["received_timestamp"]))

    def on_air(msg, info):
        speed[0] = msg.data
        pending.append((info["source_timestamp"], info["received_timestamp"]))
    subs = [node.create_subscription(Float64, "/fold_angle", on_fold, qos_profile_sensor_data),
            node.create_subscription(Float64, "/airspeed", on_air, qos_profile_sensor_data)]
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *a: stop.set())
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    lat: list = []
    with contextlib.ExitStack() as keep:
        handles = [s.handle for s in subs]
        for h in handles:
            keep.enter_context(h)
        keep.enter_context(node.context.handle)
        ws = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0, node.context.handle)
        while not stop.is_set():
            ws.clear_entities()
            for h in handles:
                ws.add_subscription(h)
            ws.wait(100_000_000)
            for _ in range(5):
                took = False
                for s, h in zip(subs, handles):
                    got = h.take_message(s.msg_type, s.raw)
                    if got is not None:
                        s.callback(*got)
                        took = True
                if not took:
                    break
                m = 1.0 - speed[0] / 25.0
                for p in pubs:
                    p.publish(Float64(data=m))
                now = time.time_ns()
                lat.extend((now - t, r - t) for t, r in pending)
                pending.clear()
    x = np.array(lat, dtype=float).reshape(-1, 2) * 1e-6

    def pct(v, qs=(50, 99, 100)):
        return [float(np.percentile(v, q)) for q in qs] if len(v) else []
    # the total, and its shares as the monitor reports them: DDS delivery, the relay's own
    # and how many took more than 2 ms, as the monitor counts them against its budget
    print(json.dumps({"inputs": len(x), "ms": pct(x[:, 0]), "delivery_ms": pct(x[:, 1], (50, 99)),
                      "in_node_ms": pct(x[:, 0] - x[:, 1], (50, 99)),
                      "over_2ms": int((x[:, 0] > 2.0).sum())}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
