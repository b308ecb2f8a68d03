"""The mock autopilot's counters: what it received (per peer and in total), what it sent, and why it dropped
what it dropped. Filled by intake.py and server.py; read as `MockAutopilot.stats` (its `summary()` is the line
`mock-autopilot` prints when it stops)."""
from __future__ import annotations

from dataclasses import dataclass, field

from offboard.mavsign import SigningStats


@dataclass
class PeerStats:
    rx_ok: int = 0
    rx_bad: int = 0
    setpoints: int = 0
    setpoints_rejected: int = 0
    signing_rejected: int = 0
    sysid: int | None = None


@dataclass
class Stats:
    """Intake and output counters (read them from MockAutopilot.stats)."""
    rx_ok: int = 0
    rx_bad: int = 0
    rx_datagrams: int = 0
    tx: int = 0                                      # messages sent
    tx_datagrams: int = 0                            # datagrams they went out in (lockstep: several per datagram)
    setpoints: int = 0
    setpoints_rejected: int = 0
    reject_reasons: dict = field(default_factory=dict)
    ignored_other_system: int = 0
    commands: dict = field(default_factory=dict)     # (command id, MAV_RESULT) -> count
    peers: dict = field(default_factory=dict)        # (host, port) -> PeerStats
    rx_unknown: int = 0                              # messages with an unknown id (not handled)
    rx_parsed: int = 0                               # datagrams handed to the parser (after rx faults)
    dgram_ok: int = 0                                # ... every message in it valid
    dgram_bad: int = 0                               # ... some bytes malformed (bad prefix/length/CRC, truncated)
    dgram_unknown: int = 0                           # ... well-formed, but an unknown message id
    dgram_rejected: int = 0                          # ... a message refused by signing
    signing: SigningStats | None = None              # signing counters (None: signing off)
    faults: dict = field(default_factory=dict)       # "rx" / "tx" -> FaultCounts (empty: no faults)
    lockstep_skipped: int = 0                        # delivered samples nobody answered (faults, see clock.py)
    lockstep_not_expected: int = 0                   # samples dropped / stale on the way out: no answer awaited

    def summary(self) -> str:
        out = (f"rx ok {self.rx_ok}, rx bad {self.rx_bad}, setpoints {self.setpoints} "
               f"(rejected {self.setpoints_rejected}), tx {self.tx} in {self.tx_datagrams} datagrams, "
               f"peers {len(self.peers)}")
        out += (f"; datagrams {self.rx_datagrams} (ok {self.dgram_ok}, bad {self.dgram_bad}, unknown id "
                f"{self.dgram_unknown}, signing-rejected {self.dgram_rejected})")
        if self.signing is not None:
            out += "; " + self.signing.summary()
        for d in ("rx", "tx"):
            c = self.faults.get(d)
            if c is not None:
                out += f"; faults {d}: {c.summary()}"
        if self.faults:
            out += f"; lockstep skipped {self.lockstep_skipped}, not awaited {self.lockstep_not_expected}"
        return out
