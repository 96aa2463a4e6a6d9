"""What a UART reading at the wrong baud rate delivers: a bit-level model of 8N1 reception.

The sender puts each byte on the line as a start bit (0), eight data bits LSB first and a stop
bit (1), back to back, the line idle (1) in between. The receiver waits for a falling edge,
samples each bit at its centre at its own rate, and delivers the byte; when the stop bit
samples 0 it is a framing error, which Linux delivers as 0x00 (termios without IGNPAR or PARMRK).
"""

from __future__ import annotations

import math


def misread(data: bytes, sent_baud: int, read_baud: int, idle_bits: int = 0) -> bytes:
    """The bytes a ``read_baud`` receiver gets from ``data`` sent at ``sent_baud``."""
    bits: list[int] = [1] * 4
    for byte in data:
        bits.append(0)
        bits += [(byte >> i) & 1 for i in range(8)]
        bits.append(1)
        bits += [1] * idle_bits
    bits += [1] * 20
    end_s = len(bits) / sent_baud

    def line(t_s: float) -> int:
        index = int(t_s * sent_baud)
        return bits[index] if index < len(bits) else 1

    out = bytearray()
    step_s = 0.25 / max(sent_baud, read_baud)
    bit_s = 1.0 / read_baud
    t = 0.0
    while t < end_s:
        if line(t) == 1:
            # Idle: jump to the next place the sent line changes or a quarter bit on.
            t = max(t + step_s, math.floor(t * sent_baud + 1) / sent_baud)
            continue
        start = t
        value = 0
        for i in range(8):
            value |= line(start + (1.5 + i) * bit_s) << i
        stop = line(start + 9.5 * bit_s)
        out.append(value if stop == 1 else 0x00)
        t = start + 9.5 * bit_s + step_s
        # After the stop sample the receiver looks for the next falling edge.
        while t < end_s and line(t) == 0 and stop == 0:
            t += step_s
    return bytes(out)
