"""Fuzz the mock while it flies: 100,000 random and mutated datagrams (bit flips, truncations, wrong lengths,
unknown message ids, wrong CRC, garbage tails) over real UDP during a lockstep offboard hover. No exception
escapes, the flight goes on, and the per-datagram counters account for every datagram sent."""
from __future__ import annotations

import asyncio
import random
import socket
import struct
import time

from pymavlink.dialects.v20 import common as mav

from hover_peer import open_pair
from offboard.mavsign import Signing

KEY = bytes(range(100, 132))


def _base_packets(signing: Signing | None = None) -> list[bytes]:
    """Valid, harmless packets (addressed to another system, or no-ops) in MAVLink 2 and 1."""
    m = mav.MAVLink(None, 200, 10)
    msgs = [
        m.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0),
        m.set_attitude_target_encode(123, 99, 1, 7, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.9),
        m.set_position_target_local_ned_encode(5, 99, 1, 1, 0, 1.0, 2.0, -3.0, 0, 0, 0, 0, 0, 0, 0, 0),
        m.command_long_encode(99, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0),
        m.param_request_read_encode(99, 1, b"COM_OF_LOSS_T", -1),
        m.timesync_encode(7, 9),
        m.statustext_encode(4, b"fuzz"),
        m.system_time_encode(1, 2),
    ]
    out = [x.pack(m) for x in msgs] + [x.pack(m, force_mavlink1=True) for x in msgs[:4]]
    if signing is not None:
        s = mav.MAVLink(None, 201, 10)
        signing.configure(s)
        out += [x.pack(s) for x in msgs]
    return out


def make_datagrams(n: int, seed: int, base: list[bytes]) -> tuple[list[bytes], dict]:
    rng = random.Random(seed)
    kinds = {k: 0 for k in ("random", "bitflip", "truncated", "length", "unknown_id", "crc", "valid", "tail",
                            "signature")}
    out = []
    for _ in range(n):
        k = rng.choice(list(kinds))
        p = bytearray(rng.choice(base))
        if k == "random":
            d = bytes(rng.getrandbits(8) for _ in range(rng.randint(20, 280)))
        elif k == "bitflip":
            for _ in range(rng.randint(1, 3)):
                i = rng.randrange(len(p) * 8)
                p[i // 8] ^= 1 << (i % 8)
            d = bytes(p)
        elif k == "truncated":
            d = bytes(p[:rng.randrange(1, len(p))])
        elif k == "length":
            p[1] = (p[1] + rng.randint(1, 255)) & 0xFF
            d = bytes(p)
        elif k == "unknown_id":
            payload = bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 255)))
            msg_id = rng.choice((0xABCDE, 0x7FFFF, 60000, 12999))       # not in the dialect
            hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, rng.randrange(256), 200, 10,
                              msg_id & 0xFFFF, msg_id >> 16)
            d = hdr + payload + bytes((rng.getrandbits(8), rng.getrandbits(8)))
        elif k == "crc":
            j = len(p) - (15 if p[0] == 0xFD and p[2] & 1 else 2)
            p[j] ^= rng.randint(1, 255)
            d = bytes(p)
        elif k == "tail":
            d = bytes(p) + bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 200)))
        elif k == "signature":
            if p[0] == 0xFD and p[2] & 1:
                p[-rng.randint(1, 6)] ^= rng.randint(1, 255)            # CRC still right: only HMAC fails
            else:
                p[len(p) // 2] ^= 0x10
            d = bytes(p)
        else:
            d = bytes(p)
        kinds[k] += 1
        out.append(d[:280])
    return out, kinds


async def _fuzz_during_flight(n: int, signing: bool, tmp_path=None):
    kw = {}
    signer = None
    if signing:
        key = tmp_path / "k"
        key.write_text(KEY.hex())
        key.chmod(0o600)
        kw = dict(signing_key=key, signing_persist=False)
        signer = Signing(KEY, link_id=7)
    mock, peer, hp = await open_pair(kw, 10 ** 9)
    if signer is not None:
        Signing(KEY, link_id=1).configure(peer.mav)
    sent_by_flyer = [0]
    raw_send = peer.send

    def counting_send(msg):
        sent_by_flyer[0] += 1
        raw_send(msg)
    peer.send = counting_send
    datagrams, kinds = make_datagrams(n, seed=2024, base=_base_packets(signer))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setblocking(False)
    target = mock.address
    st = mock.stats
    try:
        while not mock.commander.armed or mock.plant.dynamics.position_tuple[2] > -1.5:   # airborne first
            await asyncio.sleep(0.02)
        k0, t0_sim = hp.k, mock.t_s
        wall0 = time.perf_counter()
        batch = 200
        for i in range(0, n, batch):
            for d in datagrams[i:i + batch]:
                while True:
                    try:
                        sock.sendto(d, target)
                        break
                    except BlockingIOError:
                        await asyncio.sleep(0)
            deadline = time.monotonic() + 5.0                 # let the mock read this batch (no kernel drops)
            while st.rx_datagrams < i + len(datagrams[i:i + batch]) + sent_by_flyer[0] - 2 \
                    and time.monotonic() < deadline:
                await asyncio.sleep(0)
        while st.rx_datagrams < n + sent_by_flyer[0] and time.monotonic() < deadline + 5:
            await asyncio.sleep(0.001)
        wall = time.perf_counter() - wall0
        # every datagram arrived and is in exactly one bucket; the flying peer keeps sending, so compare at a
        # moment when none of its datagrams is still in the socket buffer (both counters read in one loop turn)
        deadline = time.monotonic() + 3.0
        while st.rx_datagrams != n + sent_by_flyer[0] and time.monotonic() < deadline:
            await asyncio.sleep(0.001)
        total = n + sent_by_flyer[0]
        assert st.rx_datagrams == total, (st.rx_datagrams, total)
        assert st.rx_parsed == total
        assert st.dgram_ok + st.dgram_bad + st.dgram_unknown + st.dgram_rejected == total, st.summary()
        assert st.dgram_unknown >= kinds["unknown_id"]
        assert st.dgram_bad >= kinds["truncated"] + kinds["crc"] + kinds["tail"]
        if signing:
            assert st.dgram_rejected > 0 and st.signing.rejected_bad_signature > 0
        # the flight went on: still answering samples, armed, OFFBOARD, hovering near 2 m
        assert hp.k - k0 > 100 and mock.t_s - t0_sim > 0.4
        assert mock.commander.armed and mock.commander.mode.name == "OFFBOARD"
        assert -2.5 < mock.plant.dynamics.position_tuple[2] < -1.5
        assert mock._task is not None and not mock._task.done()
        return n / wall, st.summary(), kinds
    finally:
        sock.close()
        peer.close()
        await mock.stop()


async def test_fuzz_100k_datagrams_during_flight(capsys):
    rate, summary, kinds = await _fuzz_during_flight(100_000, signing=False)
    with capsys.disabled():
        print(f"\nfuzz: {rate:,.0f} datagrams/s into the flying mock; {summary}")


async def test_fuzz_with_signing_on(tmp_path):
    await _fuzz_during_flight(20_000, signing=True, tmp_path=tmp_path)
