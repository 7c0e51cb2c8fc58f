#!/usr/bin/env python3
"""An independent MAVLink peer for the CoordField end-to-end tests, written with pymavlink.

It binds one UDP socket per UAV on 127.0.0.1, at consecutive ports from a free base it picks
itself, prints `READY <base>` on stdout and serves until its stdin closes (the Rust test
holds the pipe) or --max-seconds pass; then it writes what it saw to --out as JSON.

  record   decode everything the agents send and keep every HEARTBEAT and every
           SET_POSITION_TARGET_LOCAL_NED (header, fields, arrival time).
  vehicle  a small fake vehicle per socket: it follows the velocity setpoints addressed to it
           with a first-order lag (time constant --lag-s; the world's own kinematics are
           acceleration-limited instead), integrating from its local origin at a fixed altitude, and sends LOCAL_POSITION_NED back at --rate Hz, plus a HEARTBEAT at 1 Hz.
           --silent-uav K --silent-after S: vehicle K stops reporting S s after its first
           setpoint (the agent should report it lost).
"""

import argparse
import json
import math
import random
import select
import socket
import sys
import time

from pymavlink.dialects.v20 import common as mavlink2

VELOCITY_ONLY_MASK = 3527


def bind_consecutive(n):
    """n UDP sockets on consecutive free ports of 127.0.0.1; returns (base, sockets)."""
    for _ in range(200):
        base = random.randint(20000, 60000 - n)
        socks = []
        try:
            for i in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + i))
            for s in socks:
                s.setblocking(False)
            return base, socks
        except OSError:
            for s in socks:
                s.close()
    raise SystemExit("no free run of UDP ports")


class Recorder:
    def __init__(self, args, socks):
        self.parsers = [mavlink2.MAVLink(None) for _ in socks]
        for p in self.parsers:
            p.robust_parsing = True
        self.heartbeats = []
        self.setpoints = []
        self.other = {}
        self.bad_data = 0
        self.t0 = time.monotonic()

    def on_datagram(self, i, data, addr, sock):
        msgs = self.parsers[i].parse_buffer(data) or []
        now = time.monotonic() - self.t0
        for m in msgs:
            kind = m.get_type()
            if kind == "BAD_DATA":
                self.bad_data += 1
            elif kind == "HEARTBEAT":
                self.heartbeats.append({
                    "socket": i, "t": now, "sysid": m.get_srcSystem(), "compid": m.get_srcComponent(),
                    "type": m.type, "autopilot": m.autopilot, "system_status": m.system_status,
                    "mavlink_version": m.mavlink_version,
                })
            elif kind == "SET_POSITION_TARGET_LOCAL_NED":
                self.setpoints.append({
                    "socket": i, "t": now, "sysid": m.get_srcSystem(), "compid": m.get_srcComponent(),
                    "time_boot_ms": m.time_boot_ms, "type_mask": m.type_mask, "frame": m.coordinate_frame,
                    "target_system": m.target_system, "target_component": m.target_component,
                    "vx": m.vx, "vy": m.vy, "vz": m.vz, "z": m.z,
                })
            else:
                self.other[kind] = self.other.get(kind, 0) + 1

    def step(self, now):
        pass

    def report(self):
        return {"heartbeats": self.heartbeats, "setpoints": self.setpoints, "other": self.other,
                "bad_data": self.bad_data}


class Vehicles:
    def __init__(self, args, socks):
        self.args = args
        self.socks = socks
        n = len(socks)
        self.mav = [mavlink2.MAVLink(None, srcSystem=args.sysid_base + i, srcComponent=1) for i in range(n)]
        for m in self.mav:
            m.robust_parsing = True
        self.peer = [None] * n
        self.ned = [[0.0, 0.0, -args.altitude] for _ in range(n)]
        self.vel = [[0.0, 0.0] for _ in range(n)]
        self.want = [[0.0, 0.0] for _ in range(n)]
        self.first_setpoint = [None] * n
        self.accepted = [0] * n
        self.rejected = [0] * n
        self.positions_sent = [0] * n
        self.next_pos = 0.0
        self.next_hb = 0.0
        self.last = time.monotonic()
        self.t0 = self.last

    def on_datagram(self, i, data, addr, sock):
        self.peer[i] = addr
        for m in self.mav[i].parse_buffer(data) or []:
            if m.get_type() != "SET_POSITION_TARGET_LOCAL_NED":
                continue
            ok = (m.target_system == self.args.sysid_base + i and m.type_mask == VELOCITY_ONLY_MASK
                  and m.coordinate_frame == mavlink2.MAV_FRAME_LOCAL_NED)
            if not ok:
                self.rejected[i] += 1
                continue
            self.accepted[i] += 1
            if self.first_setpoint[i] is None:
                self.first_setpoint[i] = time.monotonic()
            self.want[i] = [m.vx, m.vy]

    def silent(self, i, now):
        a = self.args
        return (i == a.silent_uav and self.first_setpoint[i] is not None
                and now - self.first_setpoint[i] > a.silent_after)

    def step(self, now):
        dt = now - self.last
        self.last = now
        follow = 1.0 - math.exp(-dt / self.args.lag_s)
        for i in range(len(self.socks)):
            for k in range(2):
                self.vel[i][k] += (self.want[i][k] - self.vel[i][k]) * follow
            self.ned[i][0] += self.vel[i][0] * dt
            self.ned[i][1] += self.vel[i][1] * dt
        ms = int((now - self.t0) * 1000)
        for i, s in enumerate(self.socks):
            if self.peer[i] is None:
                continue
            out = []
            if now >= self.next_hb:
                out.append(self.mav[i].heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4,
                                                        0, 0, mavlink2.MAV_STATE_ACTIVE))
            if now >= self.next_pos and not self.silent(i, now):
                n, e, d = self.ned[i]
                out.append(self.mav[i].local_position_ned_encode(ms, n, e, d, self.vel[i][0], self.vel[i][1], 0.0))
                self.positions_sent[i] += 1
            for m in out:
                try:
                    s.sendto(m.pack(self.mav[i]), self.peer[i])
                except OSError:
                    pass
        if now >= self.next_hb:
            self.next_hb = now + 1.0
        if now >= self.next_pos:
            self.next_pos = now + 1.0 / self.args.rate

    def report(self):
        return {"ned": self.ned, "accepted": self.accepted, "rejected": self.rejected,
                "positions_sent": self.positions_sent}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=["record", "vehicle"])
    ap.add_argument("--uavs", type=int, required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--max-seconds", type=float, default=120.0)
    ap.add_argument("--sysid-base", type=int, default=1)
    ap.add_argument("--altitude", type=float, default=20.0)
    ap.add_argument("--lag-s", type=float, default=0.5)
    ap.add_argument("--rate", type=float, default=25.0)
    ap.add_argument("--silent-uav", type=int, default=-1)
    ap.add_argument("--silent-after", type=float, default=1e9)
    args = ap.parse_args()

    base, socks = bind_consecutive(args.uavs)
    sut = Recorder(args, socks) if args.mode == "record" else Vehicles(args, socks)
    print(f"READY {base}", flush=True)
    end = time.monotonic() + args.max_seconds
    stdin_open = True
    while time.monotonic() < end and stdin_open:
        watch = socks + [sys.stdin]
        ready, _, _ = select.select(watch, [], [], 0.01)
        for r in ready:
            if r is sys.stdin:
                if not sys.stdin.buffer.read1(4096):
                    stdin_open = False
                continue
            i = socks.index(r)
            while True:
                try:
                    data, addr = r.recvfrom(65535)
                except BlockingIOError:
                    break
                sut.on_datagram(i, data, addr, r)
        sut.step(time.monotonic())
    with open(args.out, "w") as f:
        json.dump(sut.report(), f)


if __name__ == "__main__":
    main()
