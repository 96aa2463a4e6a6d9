"""A device at the far end of a real pty, behind a symlink like /dev/serial/by-id/..., that the
link tests can unplug (the node vanishes), replug (a new node, the symlink moved to it), stall,
garble (what a UART at the wrong baud rate reads) or reset (sequence and clock from 0).

It sends 200 Hz binary SAMPLEs in bursts, as a USB converter delivers them, paced on the
monotonic clock (a late thread sends what is due, so the sample count follows real time), and
answers any host command (the bridge's REQUEST_INFO) with INFO.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
import tty
from pathlib import Path

from device_testkit import level_sample
from uart_model import misread

from bridge.protocol.binary import encode_info, encode_sample
from bridge.records import DeviceInfo

RATE_HZ = 200
BURST = 4


class PtyDevice:
    def __init__(self, link: Path) -> None:
        self.link = link
        self.master = -1
        self.node = ""
        self.mode = "normal"
        """"normal", "stalled" or "garbage" (the bytes a 115200-baud reader gets)."""
        self._seq = 0
        self._k = 0
        self._t0 = time.monotonic()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.plug()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    # -- what a person does -----------------------------------------------------------------

    def plug(self) -> None:
        """A new device node, the symlink pointing at it."""
        held: list[int] = []  # ptys held open so the new node is not the one just freed
        master, slave = os.openpty()
        while os.ttyname(slave) == self.node and len(held) < 20:
            held += (master, slave)
            master, slave = os.openpty()
        for fd in held:
            os.close(fd)
        tty.setraw(slave)
        node = os.ttyname(slave)
        os.close(slave)
        os.set_blocking(master, False)
        tmp = self.link.with_suffix(".tmp")
        tmp.symlink_to(node)
        os.replace(tmp, self.link)
        with self._lock:
            self.master, self.node = master, node

    def unplug(self) -> None:
        """The node vanishes and the symlink with it, as udev does for a pulled USB cable."""
        with self._lock:
            master, self.master = self.master, -1
        os.close(master)
        self.link.unlink()

    def reset(self) -> None:
        """The firmware reboots: sequence and clock from 0, INFO at boot."""
        with self._lock:
            self._seq = 0
            self._t0 = time.monotonic()
            self._k = 0
            self._send(encode_info(DeviceInfo(rate_hz=RATE_HZ), self._next_seq()))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        with self._lock:
            if self.master >= 0:
                os.close(self.master)
                self.master = -1
        if self.link.is_symlink():
            self.link.unlink()

    # -- the device ---------------------------------------------------------------------------

    def _next_seq(self) -> int:
        seq = self._seq
        self._seq = (self._seq + 1) & 0xFFFF
        return seq

    def _send(self, data: bytes) -> None:
        if self.master < 0:
            return
        # Nobody reading (the bridge reconnecting): the bytes are lost, as on a cable.
        with contextlib.suppress(BlockingIOError, OSError):
            os.write(self.master, data)

    def _run(self) -> None:
        while not self._stop.is_set():
            time.sleep(BURST / RATE_HZ)
            with self._lock:
                if self.master < 0:
                    continue
                try:
                    if os.read(self.master, 4096):
                        self._send(encode_info(DeviceInfo(rate_hz=RATE_HZ), self._next_seq()))
                except (BlockingIOError, OSError):
                    pass
                due = int((time.monotonic() - self._t0) * RATE_HZ)
                if self.mode == "stalled":
                    self._k = due  # the firmware hangs: its clock runs on, nothing is sent
                    continue
                frames = []
                while self._k < due:
                    self._k += 1
                    sample = level_sample(self._k, time_us=self._k * 1_000_000 // RATE_HZ)
                    frames.append(encode_sample(sample, self._next_seq()))
                if self.mode == "normal":
                    self._send(b"".join(frames))
                elif self.mode == "garbage":
                    self._send(misread(b"".join(frames), 500000, 115200))
