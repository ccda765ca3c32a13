#!/usr/bin/env python3
"""Interoperability check: `pact emulate` answers the vendors' own Python SDKs.

For each bus (Feetech via `feetech-servo-sdk` / scservo_sdk, Dynamixel via `dynamixel-sdk`):
start `pact emulate --bus <bus> --ids 1-6`, then with the vendor SDK
  1. ping every id,
  2. read Present_Position of id 1,
  3. sync-write Goal_Position to all six and torque them on,
  4. sync-read Goal_Position back (must equal what was written) and, after the servos
     have moved, Present_Position (must be within a few steps of the goals).
Exit status 0 when every check passes.

Usage: /work/venv/bin/python tools/sdk_interop/test_emulator_sdk.py [path/to/pact]
(Not part of CI: it needs the two SDKs, `pip install feetech-servo-sdk dynamixel-sdk`.)
"""

import os
import subprocess
import sys
import time

PACT = sys.argv[1] if len(sys.argv) > 1 else os.environ.get("PACT", "target/debug/pact")
IDS = [1, 2, 3, 4, 5, 6]
GOALS = [2048, 1024, 3072, 2047, 100, 4000]
FAILURES = []


def check(what, ok, detail=""):
    print(f"  [{'ok' if ok else 'FAIL'}] {what} {detail}")
    if not ok:
        FAILURES.append(what)


def start(bus):
    proc = subprocess.Popen(
        [PACT, "emulate", "--bus", bus, "--ids", "1-6"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    path = proc.stdout.readline().strip()
    if not path.startswith("/dev/"):
        proc.kill()
        raise SystemExit(f"pact emulate did not print a device path (got {path!r})")
    return proc, path


def feetech():
    import scservo_sdk as scs

    print("feetech (scservo_sdk):")
    proc, path = start("feetech")
    try:
        port = scs.PortHandler(path)
        assert port.openPort() and port.setBaudRate(1_000_000)
        ph = scs.PacketHandler(0)  # STS: little-endian
        for i in IDS:
            model, res, err = ph.ping(port, i)
            check(f"ping id {i}", res == scs.COMM_SUCCESS and err == 0 and model == 777, f"model={model}")
        pos, res, err = ph.read2ByteTxRx(port, 1, 56)
        check("read Present_Position id 1", res == scs.COMM_SUCCESS and pos == 2048, f"pos={pos}")
        for i in IDS:
            res, err = ph.write1ByteTxRx(port, i, 40, 1)
            check(f"torque on id {i}", res == scs.COMM_SUCCESS and err == 0)
        sw = scs.GroupSyncWrite(port, ph, 42, 2)
        for i, g in zip(IDS, GOALS, strict=False):
            sw.addParam(i, [scs.SCS_LOBYTE(g), scs.SCS_HIBYTE(g)])
        check("sync write Goal_Position", sw.txPacket() == scs.COMM_SUCCESS)
        for addr, name, tol, wait in [(42, "Goal_Position", 0, 0.05), (56, "Present_Position", 5, 1.5)]:
            time.sleep(wait)
            sr = scs.GroupSyncRead(port, ph, addr, 2)
            for i in IDS:
                sr.addParam(i)
            res = sr.txRxPacket()
            got = [sr.getData(i, addr, 2) for i in IDS]
            check(
                f"sync read {name}",
                res == scs.COMM_SUCCESS and all(abs(a - b) <= tol for a, b in zip(got, GOALS, strict=False)),
                f"{got}",
            )
        port.closePort()
    finally:
        proc.terminate()
        proc.wait()


def dynamixel():
    import dynamixel_sdk as dxl

    print("dynamixel (dynamixel_sdk):")
    proc, path = start("dynamixel")
    try:
        port = dxl.PortHandler(path)
        assert port.openPort() and port.setBaudRate(1_000_000)
        ph = dxl.PacketHandler(2.0)
        for i in IDS:
            model, res, err = ph.ping(port, i)
            check(f"ping id {i}", res == dxl.COMM_SUCCESS and err == 0 and model == 1200, f"model={model}")
        pos, res, err = ph.read4ByteTxRx(port, 1, 132)
        check("read Present_Position id 1", res == dxl.COMM_SUCCESS and pos == 2048, f"pos={pos}")
        for i in IDS:
            res, err = ph.write1ByteTxRx(port, i, 64, 1)
            check(f"torque on id {i}", res == dxl.COMM_SUCCESS and err == 0)
        sw = dxl.GroupSyncWrite(port, ph, 116, 4)
        for i, g in zip(IDS, GOALS, strict=False):
            sw.addParam(i, list(int(g).to_bytes(4, "little")))
        check("sync write Goal_Position", sw.txPacket() == dxl.COMM_SUCCESS)
        for addr, name, tol, wait in [(116, "Goal_Position", 0, 0.05), (132, "Present_Position", 5, 1.5)]:
            time.sleep(wait)
            sr = dxl.GroupSyncRead(port, ph, addr, 4)
            for i in IDS:
                sr.addParam(i)
            res = sr.txRxPacket()
            got = [sr.getData(i, addr, 4) for i in IDS]
            check(
                f"sync read {name}",
                res == dxl.COMM_SUCCESS and all(abs(a - b) <= tol for a, b in zip(got, GOALS, strict=False)),
                f"{got}",
            )
        port.closePort()
    finally:
        proc.terminate()
        proc.wait()


if __name__ == "__main__":
    feetech()
    dynamixel()
    if FAILURES:
        print(f"{len(FAILURES)} check(s) failed: {FAILURES}")
        sys.exit(1)
    print("all checks passed")
