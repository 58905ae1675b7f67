"""The pattern clock: as configured (``SlotSchedule``), and as the detector observes it
(``SlotClock``).

``SlotSchedule`` is DMD 2's period, phase and pattern count as configured: the starting
estimate of the period and the plausibility bound on it, never a prediction of where slots
fall. ``SlotClock`` numbers the slots the detector reports from their observed start times;
a clock off the configured period by more than ``MAX_PPM`` is ``ClockMismatch``. Why, and how
the start, the chunks, collisions and missed triggers are handled: docs/DESIGN.md, "The
controller's run, and the clock it observes".

Notes
-----
Slot n (int64, 0 for the first one) is the nearest predicted start on the tracked line

    start(n) ≈ t_ref + period · (n − n_ref)

fitted by least squares over the last ``HISTORY`` slots that arrived on time, the period shrunk
towards the configured one by its prior of ±``MAX_PPM``; so the number of slots between two
reported slots is round(Δt / tracked period).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from dmdbench.contracts.checks import check_int

MAX_PPM = 10_000.0
"""The plausibility bound on the observed pattern clock: ±1 % of the configured period."""


@dataclass(frozen=True)
class SlotSchedule:
    """The configured pattern clock: slot n nominally starts at phase_ns + n·period_ns and shows
    pattern n mod P. Only the starting estimate of ``SlotClock``, never a prediction."""

    period_ns: int
    phase_ns: int = 0
    pattern_count: int = 3

    def __post_init__(self):
        for name in ("period_ns", "phase_ns", "pattern_count"):
            check_int(f"SlotSchedule.{name}", getattr(self, name))
        if self.period_ns <= 0 or self.pattern_count <= 0:
            raise ValueError("SlotSchedule needs period_ns > 0 and pattern_count > 0")

    @property
    def rate_hz(self) -> float:
        """Centroids per second: one per pass over the pattern set."""
        return 1e9 / (self.period_ns * self.pattern_count)


class ClockMismatch(RuntimeError):
    """The observed pattern clock is implausibly far from the configured period."""


class SlotClock:
    """Stateful across blocks: the tracked line, the fit history and the chunk under way."""

    START_SLOTS = 32  # slots held to start the line together
    MIN_CHUNK, MAX_CHUNK = 8, 4096  # slots numbered with one line
    HISTORY = 4096  # on-time slots the line is fitted to
    FIT_WINDOW = 0.35  # |residual| (periods) of a slot that may feed the fit
    CHECK_SLOTS = 32  # slots in a fit before it may refuse the clock
    RESCUE = 0.75  # a start less than this far (periods) from a free index may take it
    PREDICTION = 0.05  # rms error (periods) allowed when extrapolating the line over a chunk

    def __init__(self, period_ns: int, max_ppm: float = MAX_PPM):
        self.nominal_ns = int(period_ns)
        self.max_ppm = float(max_ppm)
        self.period_ns = float(period_ns)  # the tracked period
        self.ppm = 0.0  # tracked period against the configured one
        self.jitter_ns = 0.0  # rms residual of the slot starts about the line
        self.fit_slots = 0  # slots in the last fit
        self._t_ref: float | None = None  # predicted start of slot self._n_ref
        self._n_ref = 0
        self._left = 0  # slots left in the chunk under way
        self._last_n: int | None = None  # the last slot numbered, by its start alone
        self._held: dict | None = None  # the first slots, until START_SLOTS are in
        self._hist_n = np.zeros(0, np.int64)
        self._hist_t = np.zeros(0, np.int64)
        self._new: list[tuple[np.ndarray, np.ndarray]] = []  # fit data of the chunk under way

    def stats(self) -> dict:
        return {"clock_period_ns": self.period_ns, "clock_ppm": self.ppm,
                "clock_jitter_ns_rms": self.jitter_ns}

    def index(self, slots: dict[str, np.ndarray], *, final: bool) -> dict[str, np.ndarray]:
        """The slots that can be numbered now, oldest first, with ``n`` added.

        A slot is numbered once the next slot's start is known: sampled, its ``end_ns`` (the
        next marker); per slot (``end_ns`` −1) the next slot's own start, so the last one is
        held until the next block (or the end of the run), as are the first START_SLOTS. The
        run's last sampled slot has ``ok`` cleared if its samples span other than one tracked
        slot (the others are judged by the index step to their successor, TripleAssembler)."""
        if self._held is not None:
            slots = {k: np.concatenate([self._held[k], v]) for k, v in slots.items()}
            self._held = None
        t, end = slots["t_ns"], slots["end_ns"]
        count = len(t)
        if not final and count and end[-1] < 0:
            count -= 1  # the next slot's start is still to come
        if self._t_ref is None and (count < self.START_SLOTS and not final or count == 0):
            count = 0
        if count < len(t):
            self._held = {k: v[count:] for k, v in slots.items()}
            slots = {k: v[:count] for k, v in slots.items()}
            t, end = slots["t_ns"], slots["end_ns"]
        if count == 0:
            return {**slots, "n": np.zeros(0, np.int64)}
        if self._t_ref is None:
            self._start(t[: self.START_SLOTS], slots["ok"][: self.START_SLOTS])
        # the start after the last slot: its end (sampled), the held slot's start, or none
        after = int(end[-1]) if end[-1] >= 0 else int(self._held["t_ns"][0]) if self._held else -1
        n = self._number(t, slots["ok"], after)
        out = {**slots, "n": n}
        if final and end[-1] >= 0:  # the run's last sampled slot: its own end
            span = round((float(end[-1]) - self._t_ref) / self.period_ns) + self._n_ref - n[-1]
            out["ok"] = slots["ok"].copy()
            out["ok"][-1] &= span == 1
        if final and self._new:
            self._refit()
        return out

    # -- the line ------------------------------------------------------------------------------

    def _start(self, t: np.ndarray, ok: np.ndarray) -> None:
        """The first line, from the first slots together, numbered as one chunk.

        The period is their span over the number K of periods it holds, K the sum of their
        rounded steps, each one slot at least (right for a clock grossly off the configured
        period, wrong when jitter puts one step near half a period) or the span rounded
        (right for a plausible clock, however they jitter), or it is their median step over
        the whole periods in it (right when the first or last slot is far off, which tilts
        every span): of the candidates, the one that puts the slot starts in phase (the
        largest circular mean resultant) wins, and the phase is that circular mean."""
        use = t[ok] if np.count_nonzero(ok) >= 2 else t
        span = float(use[-1] - use[0])
        direct = round(span / self.nominal_ns)
        # a step between two starts is one slot at least (a clock over twice as fast as
        # configured is measured, not aliased), none where a time stamp repeats
        gaps = np.diff(use)
        steps = int(np.where(gaps > 0, np.maximum(np.rint(gaps / self.nominal_ns), 1), 0).sum())
        periods = [span / k for k in {steps, direct - 1, direct, direct + 1} if k > 0 < span]
        if len(use) > 1:  # (of two slots the median step is the span, a candidate already)
            median = float(np.median(gaps))
            if median > 0:
                periods.append(median / max(round(median / self.nominal_ns), 1))
        best = (-1.0, float(self.nominal_ns), 0.0)
        # nearest the configured period first: of candidates that fit equally well (two whole
        # slots fit any whole number of periods), the plausible one wins
        for period in sorted(periods, key=lambda p: abs(p - self.nominal_ns)):
            angle = 2 * np.pi * (use - use[0]) / period
            c, s = float(np.cos(angle).mean()), float(np.sin(angle).mean())
            if math.hypot(c, s) > best[0]:
                best = (math.hypot(c, s), period, math.atan2(s, c))
        _, period, phase = best
        self.period_ns = period
        self._t_ref = float(use[0]) + phase / (2 * np.pi) * period  # a start near use[0]
        self._n_ref = -int(np.rint((float(t[0]) - self._t_ref) / period))  # first slot: n = 0
        self._left = len(t)

    def _number(self, t: np.ndarray, ok: np.ndarray, after: int) -> np.ndarray:
        """Indices of consecutive slots starting at ``t``, chunk by chunk (refitting after
        each); ``after``: the start of the slot that follows the last one (−1: none).

        A slot gets the index of the tracked start nearest its own, except where that index
        collides with a neighbour's while the index on its other side is free and the slot
        starts within RESCUE of it: then its trigger was more than half a period off and it
        takes the free index (a late one the lower, an early one the higher), so the
        neighbours keep theirs. A slot a whole period off (a repeated time stamp) collides."""
        n = np.empty(len(t), np.int64)
        i = 0
        while i < len(t):
            j = min(len(t), i + self._left)
            u = t[i:j] - self._t_ref
            u /= self.period_ns
            k = np.rint(u)
            nxt = t[j] if j < len(t) else after
            first = k[0] - 1 if self._last_n is None else self._last_n - self._n_ref
            last = k[-1] + 1 if nxt < 0 else round((nxt - self._t_ref) / self.period_ns)
            self._last_n = int(k[-1]) + self._n_ref  # as its start alone numbers it
            step = np.diff(k, prepend=first, append=last)  # step[m]: into slot m, m + 1: out
            u -= k  # the offset from the nearest start
            hit = np.flatnonzero(step == 0)
            if hit.size:
                self._rescue(k, u, step, hit)
            n[i:j] = k
            n[i:j] += self._n_ref
            fit = np.abs(u) <= self.FIT_WINDOW
            fit &= ok[i:j]
            self._new.append((n[i:j][fit], t[i:j][fit]))
            self._left -= j - i
            if self._left == 0:
                self._refit()
            i = j
        return n

    def _rescue(self, k, off, step, hit) -> None:
        """Move the slots around collisions (``hit``: positions of zero steps) into a free
        index beside them, where there is one and the slot starts within RESCUE of it."""
        late = hit[hit >= 1] - 1  # slots that collide with the next one (step out of them 0)
        late = late[(step[late] == 2) & (off[late] < self.RESCUE - 1)]
        early = hit[hit < len(k)]  # slots that collide with the one before (step into them 0)
        early = early[(step[early + 1] == 2) & (off[early] > 1 - self.RESCUE)]
        for where, move in ((late, -1.0), (early, 1.0)):
            k[where] += move
            off[where] -= move  # the offset from its new index, over 0.5: never in the fit

    def _refit(self) -> None:
        """Least-squares line over the history, the slope shrunk towards the configured period
        by its prior (±max_ppm); sets the line and the length of the next chunk."""
        self._hist_n = np.concatenate([self._hist_n, *(a for a, _ in self._new)])[-self.HISTORY:]
        self._hist_t = np.concatenate([self._hist_t, *(b for _, b in self._new)])[-self.HISTORY:]
        self._new = []
        nominal, hist_n, hist_t = self.nominal_ns, self._hist_n, self._hist_t
        count = len(hist_n)
        prior_var = (self.max_ppm * 1e-6 * nominal) ** 2
        slope, slope_var, res_var = self.period_ns - nominal, prior_var, self.jitter_ns ** 2
        if count == 0:
            self._left = self.MIN_CHUNK
            return
        dn = hist_n - hist_n[-1]
        x = dn.astype(np.float64)
        y = ((hist_t - hist_t[-1]) - nominal * dn).astype(np.float64)  # off the nominal line
        xm, ym = float(x.sum()) / count, float(y.sum()) / count
        dx = x - xm
        sxx = float(dx @ dx)
        if count >= 3 and sxx > 0:
            dy = y - ym
            fitted = float(dx @ dy) / sxx
            res = dy - fitted * dx
            res_var = float(res @ res) / (count - 2)
            fit_var = res_var / sxx
            if count >= self.CHECK_SLOTS:
                self._check(fitted, fit_var, count)
            shrink = prior_var / (prior_var + fit_var)
            slope, slope_var = fitted * shrink, fit_var * shrink
        self.period_ns = nominal + slope
        self._n_ref, self._t_ref = int(hist_n[-1]), float(hist_t[-1]) + ym - slope * xm
        self.ppm, self.jitter_ns, self.fit_slots = slope / nominal * 1e6, math.sqrt(res_var), count
        budget = (self.PREDICTION * nominal) ** 2 - res_var / count
        if slope_var <= 0:
            chunk = self.MAX_CHUNK
        elif budget <= 0:
            chunk = self.MIN_CHUNK
        else:
            chunk = int(math.sqrt(budget / slope_var) + xm)  # xm <= 0: from the centroid on
        self._left = min(max(chunk, self.MIN_CHUNK), self.MAX_CHUNK)

    def _check(self, slope: float, slope_var: float, count: int) -> None:
        ppm = slope / self.nominal_ns * 1e6
        se_ppm = math.sqrt(slope_var) / self.nominal_ns * 1e6
        if abs(ppm) - 4 * se_ppm > self.max_ppm:
            raise ClockMismatch(
                f"DMD 2's pattern clock runs {ppm:+.0f} ppm (± {se_ppm:.0f}) off the configured "
                f"period of {self.nominal_ns} ns (measured {self.nominal_ns + slope:.1f} ns over "
                f"{count} slots); the controller follows up to ±{self.max_ppm:.0f} ppm: check "
                "the pattern DMD's timing")
