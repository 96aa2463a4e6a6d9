"""What ``imu-bridge run`` tells the person beyond the live status line: a recording that
failed, and the run in a few lines at its end (what arrived, what was wrong with it)."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from bridge.pipeline import Pipeline
    from bridge.recording import RunRecording

log = logging.getLogger("imu-bridge")


def watch_recording(recording: RunRecording, source: object, pipeline: Pipeline) -> None:
    """A recording that fails (a full disk, a file-size limit) stops, and the bridge goes on:
    the person is told in the log and by STATUSTEXT, and SYS_STATUS shows the LOGGING bit
    unhealthy for the rest of the run."""
    from bridge.sources.capture import CaptureWriter

    if isinstance(source, CaptureWriter):
        recording.attach_capture(source)
    pipeline.set_recording_health(present=True, healthy=True)

    def failed(reason: str) -> None:
        pipeline.set_recording_health(present=True, healthy=False)
        pipeline.warn(f"Recording stopped: {reason}")

    recording.set_failure_handler(failed)


def print_summary(pipeline: Pipeline) -> None:
    """The run in one line; then, when something was wrong, what: bytes that never decoded
    (with the diagnosis), corrupt frames by reason, MAVLink packets rejected."""
    from bridge.link_diagnosis import describe
    from bridge.protocol.decoder import CORRUPT_REASONS

    s, d = pipeline.stats, pipeline.decoder.stats
    log.info(
        "done: %d samples (%d with compass), %d corrupt frames, %d lost samples, %d disconnects",
        s.samples,
        s.mag_samples,
        d.frames_corrupt,
        d.samples_lost,
        s.disconnects,
    )
    problem = pipeline.input_watch.problem
    if d.frames_ok == 0 and d.bytes_received > 0:
        why = f": {describe(problem)}" if problem is not None else ""
        log.warning("%d bytes arrived and none decoded%s", d.bytes_received, why)
    if d.frames_corrupt:
        reasons = ", ".join(
            f"{getattr(d, 'corrupt_' + r)} {r.replace('_', ' ')}"
            for r in CORRUPT_REASONS
            if getattr(d, "corrupt_" + r)
        )
        log.info("corrupt frames: %s (last: %s)", reasons, d.last_error)
    rejected = pipeline.endpoint.stats.packets_rejected
    if rejected:
        signing = pipeline.endpoint.stats.signing
        refused = f", {signing.refused} refused unsigned or badly signed" if signing else ""
        log.info("MAVLink packets rejected: %d%s", rejected, refused)
