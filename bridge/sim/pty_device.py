"""The device end of a pseudo-terminal, as a simulated board holds it.

The simulator keeps the master side and writes what the board would send; a host opens the
slave side with an ordinary serial source, exactly as it opens a USB serial port. The master is
non-blocking, so a host that reads too slowly makes writes return short instead of blocking the
simulated board, and a host that closes the port shows as the master's hang-up flag.
"""

from __future__ import annotations

import errno
import os
import select
import tty

from bridge.sources.base import SourceError


class PtyDevice:
    """One pty pair: the master fd the simulated device writes to and the slave's path.

    ``owner`` names the simulator in error messages.
    """

    def __init__(self, owner: str) -> None:
        try:
            master, slave = os.openpty()
        except OSError as exc:
            raise SourceError(f"cannot create a pseudo-terminal for {owner}: {exc}") from exc
        try:
            self.slave_name = os.ttyname(slave)
            # Raw and without echo, so host commands are not reflected back and no byte is
            # translated; the settings stay with the pty while the master is open.
            tty.setraw(slave)
            os.set_blocking(master, False)
        except OSError as exc:
            os.close(master)
            raise SourceError(f"cannot set up the pseudo-terminal of {owner}: {exc}") from exc
        finally:
            # Not holding the slave lets the master see when a host opens or closes it (hang-up).
            os.close(slave)
        self.master: int | None = master
        # One poller for the life of the pty: the hang-up check runs on every wake-up of the
        # simulated board (up to 1000 a second), so it is one system call and no allocations.
        self._poller = select.poll()
        self._poller.register(master, select.POLLIN)

    def host_attached(self) -> bool:
        """True while some process has the slave open (the master's hang-up flag is clear)."""
        if self.master is None:
            return False
        return all(not events & select.POLLHUP for _, events in self._poller.poll(0))

    def write_some(self, data: bytes | bytearray) -> int | None:
        """Write as much of ``data`` as the pty buffer takes: the byte count (0 when full), or
        None when the host has gone (EIO) or the pty is closed."""
        written = 0
        view = memoryview(data)
        while written < len(view) and self.master is not None:
            try:
                written += os.write(self.master, view[written:])
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno != errno.EIO:
                    raise
                return None
        return written if self.master is not None else None

    def read_some(self, limit: int) -> bytes:
        """What the host wrote, up to ``limit`` bytes; b"" when nothing is waiting, the host has
        gone (the next hang-up check notices) or the pty is closed."""
        if self.master is None:
            return b""
        try:
            return os.read(self.master, limit)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno != errno.EIO:
                raise
            return b""

    def close(self) -> None:
        master, self.master = self.master, None
        if master is not None:
            os.close(master)


def point_link(link: str, target: str) -> None:
    """Make ``link`` a symlink to ``target`` atomically; refuse to replace a non-link."""
    if os.path.lexists(link) and not os.path.islink(link):
        raise FileExistsError(f"{link} exists and is not a symlink; refusing to replace it")
    tmp = f"{link}.tmp-{os.getpid()}"
    if os.path.lexists(tmp):
        os.unlink(tmp)
    os.symlink(target, tmp)
    os.replace(tmp, link)
