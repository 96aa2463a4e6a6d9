"""What the walkthrough shows, as Rich text: the menu of calibrations (locked while one runs),
the progress bar, the live state of the device, the result and the before/after check. Pure
functions of the tracker's state, so the screen only copies them into its widgets."""

from __future__ import annotations

from collections.abc import Mapping

from rich.table import Table
from rich.text import Text

from tui.calibration_check import CheckLine
from tui.calibration_kinds import KINDS, POSITION_WORDS, SIX_POSITIONS, Kind, fitness_band
from tui.calibration_motion import MotionWatch
from tui.calibration_tracker import CalibrationTracker, Phase

BAR_WIDTH = 30
BAND_STYLES = {"good": "bold green", "fair": "bold yellow", "poor": "bold red"}
PHASE_WORDS = {
    Phase.STARTING: ("starting: waiting for the bridge to answer", "yellow"),
    Phase.RUNNING: ("running", "cyan"),
    Phase.WAITING: ("waiting for you: do what it says, then press Next (n)", "bold yellow"),
    Phase.MEASURING: ("measuring: keep the device as it is", "cyan"),
    Phase.ACCEPT: ("done: Accept (s) to apply the result, or Cancel (x) to throw it away", "bold"),
    Phase.SUCCESS: ("SUCCESS", "bold green"),
    Phase.FAILED: ("FAILED", "bold red"),
    Phase.CANCELLED: ("cancelled: the calibration in force stays", "yellow"),
    Phase.REFUSED: ("refused by the bridge", "bold red"),
}


def menu(tracker: CalibrationTracker, orientation_checked: bool) -> Text:
    """The calibrations and their keys; all locked while one runs."""
    text = Text()
    if tracker.remote_busy and not tracker.ours_running:
        text.append(
            "The bridge is CALIBRATING (started elsewhere): starts are locked; x cancels it.\n",
            style="bold yellow",
        )
    elif tracker.ours_running:
        text.append("Locked while this calibration runs.\n", style="yellow")
    elif not orientation_checked:
        text.append("Check the board orientation first (o).\n", style="yellow")
    for kind, info in KINDS.items():
        locked = tracker.busy or not orientation_checked
        style = "dim" if locked else ""
        if kind is tracker.kind and tracker.ours_running:
            style = "bold cyan"
        text.append(f" {info.key}  {info.title}\n", style=style)
    return text


def bar(fraction: float, width: int = BAR_WIDTH) -> str:
    filled = round(max(0.0, min(1.0, fraction)) * width)
    return "█" * filled + "░" * (width - filled)


def progress(tracker: CalibrationTracker, now_s: float) -> Text:
    """The bar and the phase in words. Gyro and level get no percentage from the bridge: the
    bar then shows the time against what the calibration normally takes, and says so."""
    text = Text()
    words, style = PHASE_WORDS.get(tracker.phase, ("", ""))
    text.append(words + "\n", style=style)
    fraction = tracker.fraction()
    kind = tracker.kind
    if kind is None:
        return text
    label = ""
    if fraction is None:
        since = tracker.answered_s if tracker.answered_s is not None else tracker.started_s
        elapsed = now_s - since if tracker.ours_running else 0.0
        expected = KINDS[kind].expected_s
        fraction = min(elapsed / expected, 0.95)
        label = f" {elapsed:.0f} s (usually up to {expected:.0f} s; the bridge gives no %)"
    elif kind is Kind.ACCEL:
        label = f" {round(fraction * 6)} of 6 positions"
    elif kind is Kind.GYRO_SCALE:
        label = f" {round(fraction * 3)} of 3 axes"
    else:
        label = f" {fraction * 100:.0f} %"
        if kind is Kind.COMPASS and tracker.compass.attempt:
            label += f" (attempt {tracker.compass.attempt})"
    text.append(bar(fraction), style="green" if tracker.phase is Phase.SUCCESS else "cyan")
    text.append(label)
    return text


def device_state(tracker: CalibrationTracker, motion: MotionWatch) -> Text:
    """Still / moving, and the position the device is in versus the one asked for."""
    text = Text("device: ")
    if motion.latest is None:
        return text.append("no IMU messages (HIGHRES_IMU / SCALED_IMU) yet", style="yellow")
    text.append("still" if motion.still else "moving", style="green" if motion.still else "yellow")
    found = motion.position()
    if tracker.kind is Kind.ACCEL and found is not None:
        position, off_deg = found
        text.append(f", {POSITION_WORDS[position]} ({off_deg:.0f}° off)")
        if tracker.step is not None and tracker.phase is Phase.WAITING:
            wanted = SIX_POSITIONS[tracker.step]
            if motion.in_position(wanted) and motion.still:
                text.append(" ✓ ready for Next", style="bold green")
            else:
                text.append(f" (wanted: {POSITION_WORDS[wanted]})", style="yellow")
    return text


def notice(tracker: CalibrationTracker, now_s: float, extra: str = "") -> Text:
    """Why it may look stuck, what went wrong, or what a key press did."""
    text = Text()
    stall = tracker.stall(now_s)
    if stall:
        text.append(f"⚠ {stall} Cancel with x.\n", style="bold yellow")
    if tracker.reason and tracker.phase in (Phase.WAITING, Phase.FAILED, Phase.REFUSED):
        style = "bold red" if tracker.phase is not Phase.WAITING else "yellow"
        prefix = "Why: " if tracker.phase is not Phase.WAITING else "Asked again: "
        text.append(prefix + tracker.reason + "\n", style=style)
    if extra:
        text.append(extra, style="italic")
    return text


def _three(values: Mapping[str, float], prefix: str, digits: int) -> str | None:
    names = [f"{prefix}_{a}" for a in "XYZ"]
    if any(n not in values for n in names):
        return None
    return ", ".join(f"{values[n]:.{digits}f}" for n in names)


def result(tracker: CalibrationTracker, params: Mapping[str, float], residual: str | None) -> Text:
    """The outcome: the bridge's own words and, per kind, the numbers that matter."""
    text = Text()
    kind = tracker.kind
    if tracker.phase not in (Phase.SUCCESS, Phase.ACCEPT, Phase.FAILED) or kind is None:
        return text
    if tracker.result:
        text.append(tracker.result + "\n", style="green" if tracker.phase is Phase.SUCCESS else "")
    if kind is Kind.ACCEL and tracker.phase is Phase.SUCCESS:
        offsets = _three(params, "INS_ACCOFFS", 3)
        scales = _three(params, "INS_ACCSCAL", 4)
        text.append(f"offsets {offsets or '(reading...)'} m/s²\n")
        text.append(f"scales  {scales or '(reading...)'}\n")
        text.append(f"residual {residual or '(computing...)'} (RMS of |a| − g at the six rests)\n")
    report = tracker.compass.report
    if kind is Kind.COMPASS and report is not None:
        fitness = float(report.fitness)
        band = fitness_band(fitness)
        text.append("fitness ")
        text.append(f"{fitness:.1f} mGauss ({band})", style=BAND_STYLES[band])
        text.append(" · green ≤ 8, yellow ≤ 16, red above (ArduPilot's COMPASS_CAL_FIT)\n")
        ofs = ", ".join(f"{v:.1f}" for v in (report.ofs_x, report.ofs_y, report.ofs_z))
        diag = ", ".join(f"{v:.3f}" for v in (report.diag_x, report.diag_y, report.diag_z))
        text.append(f"offsets {ofs} mGauss · diagonal {diag}\n")
        if tracker.phase is Phase.SUCCESS:
            text.append("applied and saved\n", style="green")
    return text


def check_table(lines: list[CheckLine]) -> Table:
    """Before / after against the ideal."""
    table = Table(title="check", title_justify="left", box=None, padding=(0, 1))
    for column in ("", "ideal", "before", "after"):
        table.add_column(column)
    for line in lines:
        style = "" if line.good is None else ("green" if line.good else "yellow")
        table.add_row(
            line.label,
            line.ideal,
            line.before or "–",
            Text(line.after or "–", style=style),
        )
    return table
