"""The live view's cost: what ``sim --view`` adds to a 30 Hz simulator loop, with a client
watching every channel.

    .venv/bin/python benchmarks/bench_view.py [--seconds 15] [--rounds 3] [--world test_track]

Each round runs the same loop twice, paced to the camera's 30 Hz on the wall clock: the
baseline (the expert drives, the simulator renders and steps) and the same loop with
:class:`~edgedrive.view.sim.SimView` serving it on 127.0.0.1 (a free port) to a Foxglove
WebSocket client in another process, subscribed to all channels. Reported, medians over the
rounds: the loop's time per step (ms, median and p95) and the view's own share of it, this
process's CPU (cores: CPU s / wall s; the SDK's server threads included, the client's not),
and the delivery latency from ``log`` to the client's receipt (ms, median and p95: the SDK
stamps each message with the wall clock when logged). The client only reads and timestamps;
its CPU is reported apart. The load average is printed, since the figures depend on it.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import numpy as np

from edgedrive.sim.expert import PurePursuitExpert
from edgedrive.sim.simulator import Simulator

CLIENT = r"""
import json, struct, sys, time
from websockets.sync.client import connect
lat, count = [], {}
with connect(sys.argv[1], subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
    topics, subs = {}, {}
    try:
        while True:
            frame = ws.recv()
            now = time.time_ns()
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "advertise":
                    new = []
                    for c in msg["channels"]:
                        sid = len(subs) + 1
                        subs[sid] = c["topic"]
                        new.append({"id": sid, "channelId": c["id"]})
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                continue
            sid, log_ns = struct.unpack_from("<IQ", frame, 1)
            lat.append((now - log_ns) / 1e6)
            count[subs[sid]] = count.get(subs[sid], 0) + 1
    except Exception:
        pass
cpu = time.process_time()
print(json.dumps({"latency_ms": lat, "count": count, "cpu_s": cpu}))
"""


def run_loop(world: str, seconds: float, view: bool) -> dict:
    """The 30 Hz loop for ``seconds`` of wall time; its figures."""
    sim = Simulator(world, seed=1)
    expert = PurePursuitExpert(sim.path, sim.robot_spec)
    obs = sim.reset()
    server = sim_view = client = None
    if view:
        from edgedrive.view.server import ViewServer
        from edgedrive.view.sim import SimView

        server = ViewServer(port=0).start()
        client = subprocess.Popen(
            [sys.executable, "-c", CLIENT, server.url], stdout=subprocess.PIPE, text=True
        )
        sim_view = SimView(sim, server, speed=0)
        if not sim_view.wait_for_viewer(60):
            raise SystemExit("bench_view: the client did not subscribe within 60 s")
    step_ms, view_ms = [], []
    t_start = time.monotonic()
    cpu0 = time.process_time()
    next_t = t_start
    while time.monotonic() - t_start < seconds:
        t0 = time.perf_counter()
        cmd = expert.step(obs, obs.stamp)
        if sim_view is not None:
            t1 = time.perf_counter()
            sim_view.step(obs, cmd)
            view_ms.append(1e3 * (time.perf_counter() - t1))
        obs = sim.step(cmd)
        step_ms.append(1e3 * (time.perf_counter() - t0))
        next_t += sim.dt
        wait = next_t - time.monotonic()
        if wait > 0:
            time.sleep(wait)
    wall = time.monotonic() - t_start
    cpu = time.process_time() - cpu0
    out = {
        "steps": len(step_ms),
        "rate_hz": len(step_ms) / wall,
        "step_ms_median": statistics.median(step_ms),
        "step_ms_p95": float(np.percentile(step_ms, 95)),
        "cpu_cores": cpu / wall,
    }
    if sim_view is not None:
        sim_view.close()
        server.stop()  # the client sees the close and reports
        text, _ = client.communicate(timeout=60)
        rep = json.loads(text)
        out.update(
            view_ms_median=statistics.median(view_ms),
            view_ms_p95=float(np.percentile(view_ms, 95)),
            delivery_ms_median=statistics.median(rep["latency_ms"]),
            delivery_ms_p95=float(np.percentile(rep["latency_ms"], 95)),
            frames_received=rep["count"].get("/camera/image", 0),
            messages_received=sum(rep["count"].values()),
            client_cpu_cores=rep["cpu_s"] / wall,
            sent=dict(sim_view.channels.sent),
        )
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=15.0, help="wall s per loop (default 15)")
    p.add_argument("--rounds", type=int, default=3, help="baseline/view pairs (default 3)")
    p.add_argument("--world", default="test_track", help="simulator world (default test_track)")
    a = p.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f} (1 min); {os.cpu_count()} CPUs")
    base, view = [], []
    for r in range(a.rounds):
        base.append(run_loop(a.world, a.seconds, view=False))
        view.append(run_loop(a.world, a.seconds, view=True))
        b, v = base[-1], view[-1]
        print(
            f"round {r + 1}: baseline {b['rate_hz']:.1f} Hz, step {b['step_ms_median']:.1f} ms, "
            f"{b['cpu_cores']:.2f} cores | view {v['rate_hz']:.1f} Hz, step "
            f"{v['step_ms_median']:.1f} ms (view {v['view_ms_median']:.1f}), "
            f"{v['cpu_cores']:.2f} cores, delivery {v['delivery_ms_median']:.2f} ms, "
            f"{v['frames_received']} of {v['sent']['camera']} frames received"
        )

    def med(runs: list[dict], key: str) -> float:
        return statistics.median(x[key] for x in runs)

    print(f"\nmedians over {a.rounds} rounds, {a.seconds:g} s each, {a.world}, 30 Hz:")
    print("| loop | rate Hz | step ms median / p95 | view ms median / p95 | CPU cores |")
    print("|---|---|---|---|---|")
    print(
        f"| baseline (no view) | {med(base, 'rate_hz'):.1f} | {med(base, 'step_ms_median'):.1f}"
        f" / {med(base, 'step_ms_p95'):.1f} | - | {med(base, 'cpu_cores'):.2f} |"
    )
    print(
        f"| sim --view, 1 client | {med(view, 'rate_hz'):.1f} | {med(view, 'step_ms_median'):.1f}"
        f" / {med(view, 'step_ms_p95'):.1f} | {med(view, 'view_ms_median'):.1f} / "
        f"{med(view, 'view_ms_p95'):.1f} | {med(view, 'cpu_cores'):.2f} |"
    )
    added_ms = med(view, "step_ms_median") - med(base, "step_ms_median")
    added_cpu = med(view, "cpu_cores") - med(base, "cpu_cores")
    print(
        f"added by the view: {added_ms:+.1f} ms a step (median), {added_cpu:+.2f} cores "
        f"({100 * added_cpu:+.0f} % of one core); delivery log -> client "
        f"{med(view, 'delivery_ms_median'):.2f} ms median, "
        f"{med(view, 'delivery_ms_p95'):.2f} ms p95; client {med(view, 'client_cpu_cores'):.2f} "
        f"cores; messages received per round {med(view, 'messages_received'):.0f}"
    )
    print(f"load average after: {os.getloadavg()[0]:.2f} (1 min)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
