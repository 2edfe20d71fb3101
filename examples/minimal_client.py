"""A master written from PROTOCOL.md alone (numpy, msgpack, stdlib): arm, take off, fly a
1 m square and land a ``python -m slave``, reading each command's result (a disarm in the
air is refused). ``--key-env VAR`` if the slave has a key."""
import argparse, hashlib, hmac, itertools, json, os, secrets, select, socket, time, zlib  # noqa

import msgpack
import numpy as np

ap = argparse.ArgumentParser(description=__doc__)
ap.add_argument("--slave", default="127.0.0.1:47002", help="ADDR:PORT the slave listens on")
ap.add_argument("--bind", default="127.0.0.1:47001", help="ADDR:PORT the slave sends to")
ap.add_argument("--key-env", default="", help="environment variable holding the HMAC key")
args = ap.parse_args()
KEY = os.environ[args.key_env].encode() if args.key_env else None
T = 16 if KEY else 4  # trailer bytes
addr = lambda s: (s.rpartition(":")[0], int(s.rpartition(":")[2]))  # noqa: E731
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(addr(args.bind))
me = {"ss": secrets.randbits(64) | 1, "n": 0, "c": "none", "cn": 0}  # session, seq, command
peer: dict = {}  # the slave's newest state datagram, plus "rx": when it arrived (ns)
seen: dict = {"err": [], "xr": [], "early": 0}  # early: refs sent before any state came

def tail(b: bytes) -> bytes:  # HMAC-SHA256 truncated to 16 bytes, else CRC-32 big-endian
    return hmac.digest(KEY, b, hashlib.sha256)[:16] if KEY else zlib.crc32(b).to_bytes(4, "big")


def tick(xi_v, xd_v=(0.0, 0.0, 0.0)) -> None:
    """Send one reference (frame V, y up), then read state reports for 10 ms (100 Hz)."""
    me["n"], now, seen["early"] = me["n"] + 1, time.monotonic_ns(), seen["early"] + (not peer)
    ec, eh, es = (peer["ts"], now - peer["rx"], peer["ss"]) if peer else (0, 0, 0)
    p = {"x": [float(v) for v in xi_v], "xd": [float(v) for v in xd_v], "q": [1.0, 0.0, 0.0, 0.0],
         "qy": [1.0, 0.0, 0.0, 0.0], "c": me["c"], "cn": me["cn"], "pl": "minimal",
         "cm": "onboard", "f": None}  # v2: the slave's own position loop, no force
    body = msgpack.packb({"v": 7, "t": "ref", "id": "master", "ss": me["ss"], "n": me["n"],
                          "ts": now, "ec": ec, "eh": eh, "es": es, "p": p})
    sock.sendto(body + tail(body), addr(args.slave))
    t_end = time.monotonic() + 0.01
    while select.select([sock], [], [], max(0.0, t_end - time.monotonic()))[0]:
        d = sock.recv(2048)
        if len(d) > T and hmac.compare_digest(tail(d[:-T]), d[-T:]):
            m = msgpack.unpackb(d[:-T])  # keep the newest of a session only
            if m["t"] == "state" and (m["ss"] != peer.get("ss") or m["n"] > peer["n"]):
                peer.update(m, rx=time.monotonic_ns())
    if peer and peer["p"]["md"] == "flying":  # ξ_r = (z_v, x_v, y_v) by q_r←v (3.10)-(3.11)
        seen["err"].append(np.linalg.norm(np.subtract(peer["p"]["x"], np.take(xi_v, [2, 0, 1]))))
        seen["xr"].append(peer["p"]["x"])


def until(mode: str, xi_v, command: str | None = None, results=("done",)) -> list:
    """Hold ``xi_v`` until the slave is in ``mode`` with a result of ``command`` (v3 cr)."""
    if command:  # repeated in every packet; the counter makes the slave act on it once
        me["c"], me["cn"] = command, me["cn"] + 1
    t_end = time.monotonic() + 30.0
    while not (peer and (p := peer["p"])["md"] == mode and p["ca"] == me["cn"]
               and p["cr"] in results):
        tick(xi_v)
        assert time.monotonic() < t_end, f"slave not {mode}, {results}: {peer.get('p')}"
    return [peer["p"]["cr"], peer["p"]["cw"]]  # the result, and why if refused/aborted


corners = [np.array(c, float) for c in ((0, 1, 0), (1, 1, 0), (1, 1, 1), (0, 1, 1), (0, 1, 0))]
until("armed", (0, 0, 0), "arm")  # with a key, acted on once our refs echo its session
until("flying", corners[0], "takeoff")  # 1 m up (y_v), then a 1 m square at 0.5 m/s
refused = until("flying", corners[0], "disarm", ("refused",))  # in the air: refused
for a, b in itertools.pairwise(corners):
    for i in range(1, (n := int(np.linalg.norm(b - a) / 0.5 / 0.01)) + 1):
        tick(a + (b - a) * i / n, (b - a) / (n * 0.01))
until("landed", corners[0], "land")
until("idle", corners[0], "disarm")
xr, err = np.array(seen["xr"]), np.array(seen["err"])
print(json.dumps({"final_mode": peer["p"]["md"], "armed": peer["p"]["ar"], "disarm_in_air": refused,
                  "max_altitude_m": round(float(xr[:, 2].max()), 3),
                  "extent_xy_m": np.ptp(xr[:, :2], 0).round(3).tolist(),
                  "rms_error_m": round(float(np.sqrt(np.mean(err**2))), 3),
                  "refs_before_first_state": seen["early"]}))
