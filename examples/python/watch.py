#!/usr/bin/env python3
"""Watch a live run from outside, with iceoryx2's own Python binding (PyPI iceoryx2 0.10).

Subscribes to the run's `<id>/record` service (one `asmc_cbf::Record` per control
period, published by the plant) and prints, per period, the true pose and the
end-to-end latency of the ring (State published -> Safe taken by the plant). The
layout below is the README's message table ("Watching a run from any iceoryx2
client"); the binding refuses to open the service if its size or alignment differ.

    runtime ls                      # the live runs' ids
    python3 examples/python/watch.py RUN_ID [--periods N] [--timeout S]

It ends after the run's `finished` record, after N period records, or after S seconds
without a record; the last line sums up what it received.
"""

import argparse
import ctypes
import sys
import time

import iceoryx2 as iox2

MAX_OBSTACLES = 64  # asmc_cbf::config::MAX_OBSTACLES
KIND_PERIOD, KIND_FINISHED = 1, 2
SOURCES = {0: "fresh", 1: "hold", 2: "brake", 3: "stop"}
FAULTS = {0: "none", 1: "missing", 2: "late", 3: "stale", 4: "non_finite", 5: "out_of_limits"}


class RefWire(ctypes.Structure):
    _fields_ = [(n, ctypes.c_double) for n in ("x_m", "y_m", "theta_rad", "v_mps", "w_radps")]


class Stamps(ctypes.Structure):
    _fields_ = [
        (n, ctypes.c_uint64)
        for n in (
            "state_pub_ns",
            "ctrl_recv_ns",
            "ctrl_pub_ns",
            "cbf_recv_ns",
            "cbf_pub_ns",
            "ctrl_compute_ns",
            "cbf_compute_ns",
            "bridge_out_ns",
            "bridge_in_ns",
        )
    ]


class Record(ctypes.Structure):
    """asmc_cbf::msg::Record, #[repr(C)]."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("kind", ctypes.c_uint8),
        ("fault", ctypes.c_uint8),
        ("source", ctypes.c_uint8),
        ("path", ctypes.c_uint8),
        ("active", ctypes.c_uint8),
        ("infeasible", ctypes.c_uint8),
        ("_pad", ctypes.c_uint8 * 2),
        ("n_obstacles", ctypes.c_uint32),
        ("t_s", ctypes.c_double),
        ("pose", ctypes.c_double * 3),
        ("measured", ctypes.c_double * 3),
        ("reference", RefWire),
        ("u_nom", ctypes.c_double * 2),
        ("u_safe", ctypes.c_double * 2),
        ("u_applied", ctypes.c_double * 2),
        ("rho", ctypes.c_double * 2),
        ("s", ctypes.c_double * 2),
        ("h", ctypes.c_double * MAX_OBSTACLES),
        ("clearance_m", ctypes.c_double * MAX_OBSTACLES),
        ("stamps", Stamps),
        ("plant_recv_ns", ctypes.c_uint64),
        ("plant_compute_ns", ctypes.c_uint64),
        ("tick_overshoot_ns", ctypes.c_uint64),
        ("faults_total", ctypes.c_uint64),
        ("stale_mask", ctypes.c_uint64),
        ("filter_pose", ctypes.c_double * 3),
        ("sensor_margin_m", ctypes.c_double),
    ]

    @staticmethod
    def type_name() -> str:
        return "asmc_cbf::Record"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_id", help="the run id (`runtime ls`)")
    ap.add_argument("--periods", type=int, default=0, help="stop after N period records")
    ap.add_argument("--timeout", type=float, default=5.0, help="stop after S s without a record")
    a = ap.parse_args()

    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    name = iox2.ServiceName.new(f"{a.run_id}/record")
    try:
        service = node.service_builder(name).publish_subscribe(Record).open()
    except Exception as e:  # the binding's errors name the cause (no such service, layout)
        print(f"watch.py: cannot open {a.run_id}/record: {e!r}", file=sys.stderr)
        return 1
    sub = service.subscriber_builder().create()

    periods, seqs, finished = 0, [], False
    last = time.monotonic()
    while not finished and (a.periods == 0 or periods < a.periods):
        got = False
        while True:
            sample = sub.receive()
            if sample is None:
                break
            got = True
            r = sample.payload().contents
            if r.kind == KIND_FINISHED:
                finished = True
            elif r.kind == KIND_PERIOD:
                periods += 1
                seqs.append(r.seq)
                fresh = r.plant_recv_ns != 0 and r.stamps.state_pub_ns != 0
                e2e = f"{(r.plant_recv_ns - r.stamps.state_pub_ns) / 1e6:7.3f} ms" if fresh else "      - ms"
                print(
                    f"seq {r.seq:5d}  t {r.t_s:7.3f} s  pose x {r.pose[0]:8.4f} m  y {r.pose[1]:8.4f} m"
                    f"  theta {r.pose[2]:8.4f} rad  e2e {e2e}  {SOURCES.get(r.source, '?')}"
                    f"  fault {FAULTS.get(r.fault, '?')}",
                    flush=True,
                )
            del sample
        now = time.monotonic()
        if got:
            last = now
        elif now - last > a.timeout:
            break
        time.sleep(0.005)
    span = f"seq {seqs[0]}..{seqs[-1]}" if seqs else "none"
    gaps = sum(1 for x, y in zip(seqs, seqs[1:]) if y != x + 1)
    print(
        f"watch.py: {periods} period records ({span}), {gaps} gaps, "
        f"{'finished record seen' if finished else 'no finished record'}",
        flush=True,
    )
    return 0 if periods > 0 else 1


if __name__ == "__main__":
    sys.exit(main())
