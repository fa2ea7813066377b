"""Run-time parameter blocks: a controller's parameters as bytes that the exported code
loads without being rebuilt (``cmmsd export --params-only``; issue 22, item 1).

Each learning iteration changes the masses and gains, not the code: the drive keeps
its firmware and loads a new block at standstill. A block is checked on load, in the
exported C (``cmmsd_af_params_load``, ``cmmsd_cascade_params_load``) as here
(:func:`decode_block`): its length, magic, layout version, CRC-32, controller kind, the
number of masses, the sampling period (exactly the code's; the task's cycle within
1e-6 of it, in C), and every value's range. A failing check returns an error code and leaves the caller's parameters as
they were.

Layout (version 2: version 1's AF block without the friction terms is refused by
version), little-endian, IEEE 754 doubles::

    offset  size  field
    0       8     magic "CMMSDPB1"
    8       4     u32 layout version (2)
    12      4     u32 kind (1: acceleration feedback, 2: cascade)
    16      4     u32 number of masses N (the chain the code was exported for)
    20      4     u32 hold_samples (the supervision's)
    24      8     f64 sampling period Ts [s]
    32      8     f64 force limit [N] (> 0; inf allowed)
    40      8     f64 start tolerance [m] (> 0; inf allowed)
    48      32    the session's state digest (SHA-256; zeros: none)
    80      8 n   f64 values: AF: k_1, k_2, m_1 .. m_N, then the friction
                  feed-forward's b [N s/m], c [N], f_0 [N] (0 without; n = N + 5);
                  cascade: k_p, K_v, K_v / T_i, c_v, m_ff, alpha (n = 6)
    80+8n   4     u32 CRC-32 (IEEE 802.3, as zlib.crc32) of every byte before it

The JSON document beside it (``export.json``'s ``parameter_blocks``) gives the same
fields by name.
"""

from __future__ import annotations

import hashlib
import math
import struct
import zlib
from dataclasses import dataclass

from ..errors import ParameterError

MAGIC = b"CMMSDPB1"
LAYOUT_VERSION = 2
KIND_ACCELERATION_FEEDBACK = 1
KIND_CASCADE = 2
HEADER = struct.Struct("<8sIIIIddd32s")  # through the digest: 80 bytes
CASCADE_VALUES = 6
TASK_PERIOD_TOLERANCE = 1e-6  # relative: the task's cycle against the code's period

# the error codes of the C loaders and of decode_block, by name
ERRORS = {1: "length", 2: "magic", 3: "version", 4: "crc", 5: "kind", 6: "masses",
          7: "period", 8: "value"}


class ParameterBlockError(ParameterError):
    """A parameter block that fails a check on load (its ``code`` as the C loader's)."""

    def __init__(self, name: str, value, allowed: str, code: int) -> None:
        super().__init__(name, value, allowed)
        self.code = code


@dataclass(frozen=True)
class ParameterBlock:
    """What a block holds (SI units)."""

    kind: int
    n_masses: int
    hold_samples: int
    period: float
    force_limit: float
    start_tolerance: float
    digest: bytes
    values: tuple[float, ...]


def block_size(kind: int, n_masses: int) -> int:
    n = n_masses + 5 if kind == KIND_ACCELERATION_FEEDBACK else CASCADE_VALUES
    return HEADER.size + 8 * n + 4


def _digest(text: str | None) -> bytes:
    if not text:
        return bytes(32)
    try:
        raw = bytes.fromhex(text)
    except ValueError:
        raw = b""
    return raw if len(raw) == 32 else hashlib.sha256(text.encode("utf-8")).digest()


def encode_block(kind: int, n_masses: int, values, *, period: float, force_limit: float,
                 start_tolerance: float, hold_samples: int, digest: str | None = None) -> bytes:
    """The bytes of one block; ``digest``: the session state's SHA-256 (hex)."""
    values = tuple(float(v) for v in values)
    expected = (block_size(kind, n_masses) - HEADER.size - 4) // 8
    if len(values) != expected:
        raise ParameterBlockError("values", len(values), f"must be {expected} numbers", 8)
    body = HEADER.pack(MAGIC, LAYOUT_VERSION, kind, n_masses, hold_samples, period,
                       force_limit, start_tolerance, _digest(digest))
    body += struct.pack(f"<{len(values)}d", *values)
    return body + struct.pack("<I", zlib.crc32(body))


def af_block(spec, digest: str | None = None) -> bytes:
    """The acceleration feedback block of a :class:`~cmmsd.export.spec.ControllerExport`."""
    af = spec.acceleration_feedback
    return encode_block(KIND_ACCELERATION_FEEDBACK, spec.n_masses,
                        (af.derivative_gain, af.proportional_gain, *af.masses,
                         *spec.friction_terms),
                        period=spec.period, force_limit=spec.force_limit,
                        start_tolerance=spec.supervision.start_tolerance,
                        hold_samples=spec.supervision.hold_samples, digest=digest)


def cascade_block(spec, cascade, digest: str | None = None) -> bytes:
    """The block of one of the export's cascades (a :class:`CascadeExport`)."""
    c = cascade.controller
    p = c.kernel_parameters()
    alpha = c.filter_coefficient(spec.period) if p[5] > 0.0 else 1.0
    return encode_block(KIND_CASCADE, spec.n_masses, (p[0], p[1], p[2], p[3], p[4], alpha),
                        period=spec.period, force_limit=spec.force_limit,
                        start_tolerance=spec.supervision.start_tolerance,
                        hold_samples=spec.supervision.hold_samples, digest=digest)


def decode_block(data: bytes, *, kind: int, n_masses: int, period: float) -> ParameterBlock:
    """A block checked as the C loader checks it, for a code of ``n_masses`` masses
    running every ``period`` seconds; :class:`ParameterBlockError` names the failed
    check and carries the loader's code."""
    size = block_size(kind, n_masses)
    if len(data) != size:
        raise ParameterBlockError("block", f"{len(data)} bytes", f"must be {size} bytes", 1)
    magic, version, got_kind, got_n, hold, ts, limit, tolerance, digest = \
        HEADER.unpack_from(data)
    if magic != MAGIC:
        raise ParameterBlockError("block.magic", magic, f"must be {MAGIC!r}", 2)
    if version != LAYOUT_VERSION:
        raise ParameterBlockError("block.version", version, f"must be {LAYOUT_VERSION}", 3)
    (crc,) = struct.unpack_from("<I", data, size - 4)
    if crc != zlib.crc32(data[:size - 4]):
        raise ParameterBlockError("block.crc", f"{crc:08x}", "must be the CRC-32 of the "
                                  "block (damaged or edited)", 4)
    if got_kind != kind:
        raise ParameterBlockError("block.kind", got_kind, f"must be {kind}", 5)
    if got_n != n_masses:
        raise ParameterBlockError("block.n_masses", got_n, f"must be {n_masses}", 6)
    if ts != period:
        raise ParameterBlockError("block.period", ts, f"must be the code's period {period!r} s",
                                  7)
    n_values = (size - 4 - HEADER.size) // 8
    values = struct.unpack_from(f"<{n_values}d", data, HEADER.size)
    finite = all(math.isfinite(v) for v in values)
    if not (finite and limit > 0.0 and tolerance > 0.0 and hold <= 1_000_000
            and _values_in_range(kind, values)):
        raise ParameterBlockError("block.values", values, "must be finite, gains and masses "
                                  "> 0 (AF), the limit and tolerance > 0", 8)
    return ParameterBlock(kind, got_n, hold, ts, limit, tolerance, digest, values)


def _values_in_range(kind: int, values) -> bool:
    if kind == KIND_ACCELERATION_FEEDBACK:
        return all(v > 0.0 for v in values[:-3])  # k_1, k_2 and every mass; the friction
        # terms are finite (checked above), of any sign
    kp, kv, ki, cv, mff, alpha = values
    return kp > 0.0 and kv > 0.0 and ki >= 0.0 and cv in (0.0, 1.0) and mff >= 0.0 \
        and 0.0 < alpha <= 1.0
