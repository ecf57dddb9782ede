"""A new identification against a reference model (the shipped one, say), on the same validation data."""

from __future__ import annotations

from dataclasses import dataclass

from flightsim.identification import oe
from flightsim.identification.data import Record
from flightsim.identification.model import ObjectModel


@dataclass(frozen=True, slots=True)
class ChannelComparison:
    """One channel of two models, scored on the same validation segments.

    Attributes
    ----------
    channel : str
    fit_pct, reference_fit_pct : float
        Validation fit of the new and the reference model [%] (``oe.fit_percent``).
    dc_gain, reference_dc_gain : float
    order, reference_order, delay, reference_delay : int
    """

    channel: str
    fit_pct: float
    reference_fit_pct: float
    dc_gain: float
    reference_dc_gain: float
    order: int
    reference_order: int
    delay: int
    reference_delay: int


def compare_models(model: ObjectModel, reference: ObjectModel, segments: list[tuple[Record, int]]
                   ) -> list[ChannelComparison]:
    """Score both models per channel on ``segments`` ((record, first scored sample) pairs).

    Both are simulated over the whole record from the steady state of its first setpoint and
    scored from the segment's start, as the identification scores its candidates.
    """
    out = []
    for c, (ch, ref) in enumerate(zip(model.channels, reference.channels)):
        ys = [r.y[s:, c] for r, s in segments]
        fits = [oe.fit_percent(ys, [m.simulate(r.u[:, c])[s:] for r, s in segments]) for m in (ch, ref)]
        out.append(ChannelComparison(ch.name, fits[0], fits[1], ch.dc_gain, ref.dc_gain, ch.order, ref.order,
                                     ch.delay, ref.delay))
    return out


def table(rows: list[ChannelComparison], name: str, reference_name: str) -> str:
    """The comparison as aligned text."""
    lines = [f"  against {reference_name}:",
             (f"  {'channel':8s} {'fit %':>8s} {'ref fit %':>10s} {'dc gain':>8s} {'ref dc':>8s} {'order':>5s} "
             f"{'ref':>4s} {'delay':>5s} {'ref':>4s}")]
    for r in rows:
        lines.append(f"  {r.channel:8s} {r.fit_pct:8.2f} {r.reference_fit_pct:10.2f} {r.dc_gain:8.4f} "
                     f"{r.reference_dc_gain:8.4f} {r.order:5d} {r.reference_order:4d} {r.delay:5d} "
                     f"{r.reference_delay:4d}")
    worst = max(abs(r.fit_pct - r.reference_fit_pct) for r in rows) if rows else float("nan")
    lines.append(f"  largest fit difference {worst:.2f} points ({name} vs {reference_name})")
    return "\n".join(lines)
