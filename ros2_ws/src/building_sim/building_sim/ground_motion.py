"""Ground motions: none, a sinusoid, the El Centro 1940 NS record, and a user's CSV record.

Every ground motion is a ground *acceleration* a_g(t) in m/s^2 sampled at the
simulation's sample times (held constant over a sample, as the ZOH model assumes).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

ELCENTRO_FILE = 'elcentro_1940_ns.csv'


def elcentro_record() -> tuple[np.ndarray, np.ndarray]:
    """(time_s, acceleration_m_s2) of El Centro 1940 NS (PEER I-ELC180, dt = 0.01 s).

    Provenance: ``building_sim/data/elcentro_1940_ns.md``.
    """
    path = resources.files('building_sim') / 'data' / ELCENTRO_FILE
    with resources.as_file(path) as csv_path:
        table = np.loadtxt(csv_path, delimiter=',', skiprows=1)
    return table[:, 0], table[:, 1]


def read_record_csv(path: str | Path) -> np.ndarray:
    """Ground accelerations (m/s^2) of a user's record: one value per line, equally spaced
    (the spacing is given beside the file, ``dt_s``); a first line of text is a header and
    ``#`` starts a comment. A bad file is a ``ValueError`` naming file and line."""
    try:
        text = Path(path).read_text()
    except OSError as error:
        raise ValueError(f'{path}: cannot read ground motion record ({error.strerror})') from None
    except UnicodeDecodeError as error:
        raise ValueError(f'{path}: not a text (UTF-8) file: byte {error.start}') from None
    values: list[float] = []
    header_allowed = True
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split('#', 1)[0].strip()
        if not line:
            continue
        try:
            value = float(line)
        except ValueError:
            if header_allowed:
                header_allowed = False
                continue
            raise ValueError(f'{path}:{number}: expected one acceleration (m/s^2) per line, '
                             f'got {line!r}') from None
        if value != value or abs(value) == float('inf'):
            raise ValueError(f'{path}:{number}: acceleration must be finite, got {line!r}')
        header_allowed = False
        values.append(value)
    if len(values) < 2:
        raise ValueError(f'{path}: a record needs at least 2 accelerations, has {len(values)}')
    return np.array(values)


@dataclass(frozen=True)
class GroundMotion:
    """A ground acceleration history.

    kind: ``none``; ``sinusoid`` (``amplitude`` and ``frequency_hz``; ``amplitude_of``
    says whether the amplitude is of the ground *displacement* in m - the paper's
    "10 mm, 2 Hz", giving a peak acceleration of A (2 pi f)^2 = 1.58 m/s^2 - or of the
    *acceleration* in m/s^2); ``elcentro`` (the record scaled so that its peak absolute
    acceleration is ``peak_m_s2``, 1 m/s^2 in the paper, linearly interpolated from
    its 10 ms samples); ``csv`` (a user's record, see :func:`read_record_csv`: ``file``
    sampled every ``dt_s``, scaled to a peak of ``peak_m_s2`` or, with ``peak_m_s2`` None,
    as recorded). ``start_s`` delays the motion; before it, and after the record or
    ``end_s``, the ground is still.
    """

    kind: str = 'none'
    amplitude: float = 0.0
    amplitude_of: str = 'displacement'
    frequency_hz: float = 0.0
    peak_m_s2: float | None = 1.0
    start_s: float = 0.0
    end_s: float | None = None
    file: str = ''              # csv only: path of the record
    dt_s: float = 0.0           # csv only: spacing of its samples (s)

    KINDS = ('none', 'sinusoid', 'elcentro', 'csv')

    def _record(self) -> tuple[np.ndarray, np.ndarray]:
        """(time_s, acceleration_m_s2) of the elcentro or csv record, before scaling."""
        if self.kind == 'elcentro':
            return elcentro_record()
        accel = read_record_csv(self.file)
        return np.arange(len(accel)) * self.dt_s, accel

    def acceleration(self, time_s: np.ndarray) -> np.ndarray:
        """a_g (m/s^2) at the given times (s)."""
        time_s = np.asarray(time_s, dtype=float)
        local = time_s - self.start_s
        if self.kind == 'none':
            accel = np.zeros_like(time_s)
        elif self.kind == 'sinusoid':
            omega = 2 * np.pi * self.frequency_hz
            if self.amplitude_of == 'displacement':
                # x_g = A sin(w t)  ->  a_g = -A w^2 sin(w t)
                accel = -self.amplitude * omega**2 * np.sin(omega * local)
            else:
                accel = self.amplitude * np.sin(omega * local)
        elif self.kind in ('elcentro', 'csv'):
            record_time, record_accel = self._record()
            scale = 1.0 if self.peak_m_s2 is None else \
                self.peak_m_s2 / np.max(np.abs(record_accel))
            accel = scale * np.interp(local, record_time, record_accel, left=0.0, right=0.0)
        else:
            raise ValueError(f'unknown ground motion kind {self.kind!r}')
        active = local >= 0
        if self.end_s is not None:
            active &= time_s < self.end_s
        return np.where(active, accel, 0.0)

    def active(self, time_s: np.ndarray) -> np.ndarray:
        """Whether the ground moves at these times (for the fault-truth topic)."""
        time_s = np.asarray(time_s, dtype=float)
        if self.kind == 'none':
            return np.zeros(time_s.shape, dtype=bool)
        end = self.end_s
        if end is None and self.kind in ('elcentro', 'csv'):
            end = self.start_s + self._record()[0][-1]
        mask = time_s >= self.start_s
        return mask & (time_s < end) if end is not None else mask
