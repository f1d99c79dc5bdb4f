"""Race tracks: a TUM-format centre line prepared for a Frenet-frame MPC.

A TUM racetrack file (the format of the TUM racetrack database, and of the lab tracks in
``../shared/data/tracks/lab/``) lists a closed centre line and the distances to the right
and left boundaries: columns ``x_m, y_m, w_tr_right_m, w_tr_left_m`` in metres, with a
header line, a header commented with ``#``, or none.

Preparation (:func:`load_track`), as the authors prepared their tracks: the widths are
smoothed (Savitzky–Golay, periodic), the centre line is fitted with a periodic smoothing
spline (SciPy's FITPACK ``splprep``, degree 5, points weighted by the inverse track width
so that narrow sections are followed more closely), each width is reduced by the spline's
distance from the raw point it replaces (the boundaries stay where the file put them), and
the result is sampled uniformly in arc length. Heading and curvature come from the
spline's derivatives, not from finite differences.

Frenet coordinates ``(s, n, μ)``: arc length along the centre line, signed lateral offset
(positive to the left of the driving direction) and heading relative to the centre line's.
"""

from __future__ import annotations

import functools
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hypermpc.errors import UserError

__all__ = ["Track", "TrackError", "load_track", "TUM_COLUMNS", "lab_track_dir"]

TUM_COLUMNS = ("x_m", "y_m", "w_tr_right_m", "w_tr_left_m")
"""The columns of a TUM racetrack file, in order."""


class TrackError(UserError, ValueError):
    """A track file that cannot be read as a closed TUM-format centre line."""


def lab_track_dir() -> Path | None:
    """``../shared/data/tracks/lab`` beside the project (working directory or checkout)."""
    relative = Path("..") / "shared" / "data" / "tracks" / "lab"
    for root in (Path.cwd(), *Path(__file__).resolve().parents):
        if (root / relative).is_dir():
            return (root / relative).resolve()
    return None


def _wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def _read_tum(path: Path) -> np.ndarray:
    try:
        text = path.read_text()
    except OSError as err:
        raise TrackError(f"track file {path}: cannot be read ({err.strerror})") from err
    lines = [line for line in text.splitlines() if line.strip()]
    if lines and lines[0].lstrip().startswith("#"):
        lines[0] = lines[0].lstrip()[1:]
    header = [c.strip() for c in lines[0].split(",")] if lines else []
    if header and not _is_number(header[0]):
        if tuple(header[:4]) != TUM_COLUMNS:
            raise TrackError(f"track file {path}: the columns {header} are not a TUM "
                             f"racetrack file's {list(TUM_COLUMNS)}")
        lines = lines[1:]
    lines = [line for line in lines if not line.lstrip().startswith("#")]
    try:
        data = np.loadtxt(io.StringIO("\n".join(lines)), delimiter=",", ndmin=2)
    except ValueError as err:
        raise TrackError(f"track file {path}: not a table of numbers ({err})") from err
    if data.shape[1] < 4:
        raise TrackError(f"track file {path}: {data.shape[1]} columns; a TUM racetrack file "
                         f"has {list(TUM_COLUMNS)}")
    data = data[:, :4]
    if len(data) < 8:
        raise TrackError(f"track file {path}: {len(data)} points; a closed track needs at "
                         "least 8")
    if not np.all(np.isfinite(data)):
        row = int(np.argwhere(~np.isfinite(data))[0, 0])
        raise TrackError(f"track file {path}: a missing or non-finite value in data row "
                         f"{row + 1}")
    if np.any(data[:, 2:] <= 0):
        row = int(np.argwhere(data[:, 2:] <= 0)[0, 0])
        raise TrackError(f"track file {path}: data row {row + 1} has a track width <= 0")
    return data


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


@dataclass(frozen=True, eq=False)
class Track:
    """A closed track sampled uniformly in arc length (arrays of equal length ``M``).

    Attributes:
        name: the file's stem.
        s: arc length of the samples, ``0 … length`` exclusive [m].
        x, y: centre line [m]; heading: its direction [rad]; curvature: [1/m], positive
            turning left.
        width_left, width_right: distances from the centre line to the boundaries [m].
        length: the closed centre line's length [m].
        spline: FITPACK's representation ``(t, c, k)`` of the fitted centre line.
        spline_arc: ``[2, D]`` arc length against the spline's parameter, densely sampled.
    """

    name: str
    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray
    width_left: np.ndarray
    width_right: np.ndarray
    length: float
    spline: tuple
    spline_arc: np.ndarray

    @functools.cached_property
    def _closed(self) -> dict[str, np.ndarray]:
        # the samples with the first repeated at s = length, for periodic interpolation
        return {name: np.append(getattr(self, name), getattr(self, name)[0])
                for name in ("curvature", "width_left", "width_right")} | {
                    "s": np.append(self.s, self.length)}

    def _interp(self, name: str, s):
        closed = self._closed
        return np.interp(np.mod(np.asarray(s, float), self.length), closed["s"], closed[name])

    def curvature_at(self, s) -> np.ndarray:
        """Curvature at arc lengths ``s`` (any, taken modulo the length) [1/m]."""
        return self._interp("curvature", s)

    def widths_at(self, s) -> tuple[np.ndarray, np.ndarray]:
        """``(left, right)`` boundary distances at ``s`` [m]."""
        return self._interp("width_left", s), self._interp("width_right", s)

    def _u(self, s):
        s = np.mod(np.asarray(s, float), self.length)
        return np.interp(s, self.spline_arc[0], self.spline_arc[1])

    def centre_at(self, s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centre-line ``(x, y, heading)`` at ``s``, on the fitted spline."""
        from scipy.interpolate import splev

        u = self._u(s)
        x, y = splev(u, self.spline)
        dx, dy = splev(u, self.spline, der=1)
        return np.asarray(x), np.asarray(y), np.arctan2(dy, dx)

    def to_cartesian(self, s, n, mu=0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Frenet ``(s, n, μ)`` → Cartesian ``(x, y, yaw)``."""
        xc, yc, psi = self.centre_at(s)
        n = np.asarray(n, float)
        return xc - n * np.sin(psi), yc + n * np.cos(psi), _wrap(psi + np.asarray(mu, float))

    def to_frenet(self, x, y, yaw=0.0, iterations: int = 2
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cartesian ``(x, y, yaw)`` → Frenet ``(s, n, μ)``: the nearest sample, then Newton
        steps on the spline to the foot of the perpendicular. Arrays of any (equal) shape.

        Unique where ``|n| < 1/|κ|`` (inside a bend the frame is singular at its centre)."""
        x, y = np.asarray(x, float), np.asarray(y, float)
        px, py = x.reshape(-1), y.reshape(-1)
        nearest = np.argmin((self.x[None] - px[:, None]) ** 2
                            + (self.y[None] - py[:, None]) ** 2, axis=1)
        s = self.s[nearest]
        for _ in range(iterations):
            xc, yc, psi = self.centre_at(s)
            along = np.cos(psi) * (px - xc) + np.sin(psi) * (py - yc)
            n = np.cos(psi) * (py - yc) - np.sin(psi) * (px - xc)
            s = s + along / np.maximum(1.0 - n * self.curvature_at(s), 0.2)
        s = np.mod(s, self.length)
        xc, yc, psi = self.centre_at(s)
        n = np.cos(psi) * (py - yc) - np.sin(psi) * (px - xc)
        mu = _wrap(np.broadcast_to(np.asarray(yaw, float), x.shape).reshape(-1) - psi)
        return s.reshape(x.shape), n.reshape(x.shape), mu.reshape(x.shape)


def load_track(path, *, reverse: bool = False, smoothing: float = 0.035,
               points_per_meter: float = 20.0, width_window: int = 11) -> Track:
    """Read and prepare a TUM-format track file (module docstring).

    Args:
        path: the CSV file.
        reverse: drive the centre line against the file's point order.
        smoothing: the root-mean-square distance the centre-line spline may keep from the
            file's points, as a fraction of the local track width [-] (FITPACK's smoothing
            factor is ``s = M · smoothing²`` for ``M`` points; the default is about the
            authors' ``s = 2`` on their lab tracks of some 1,600 points).
        points_per_meter: sampling density of the prepared track [1/m].
        width_window: Savitzky–Golay window of the width smoothing [points] (odd).

    Raises:
        TrackError: the file is not a readable closed TUM-format track.
    """
    from scipy.interpolate import splev, splprep
    from scipy.signal import savgol_filter

    path = Path(path)
    data = _read_tum(path)
    if reverse:
        data = data[::-1]
        data[:, [2, 3]] = data[:, [3, 2]]  # right and left swap with the direction
    if np.hypot(*(data[0, :2] - data[-1, :2])) < 1e-9:
        data = data[:-1]  # a file that repeats its first point
    x, y, w_right, w_left = data.T
    window = min(width_window, len(data) - (len(data) + 1) % 2)
    w_right = savgol_filter(w_right, window, 3, mode="wrap")
    w_left = savgol_filter(w_left, window, 3, mode="wrap")
    step = np.hypot(np.diff(x, append=x[0]), np.diff(y, append=y[0]))
    if np.any(step < 1e-9):
        row = int(np.argmax(step < 1e-9))
        raise TrackError(f"track file {path}: data rows {row + 1} and {row + 2} are the same "
                         "point")
    closure = step[-1]
    if closure > 10 * np.median(step[:-1]):
        raise TrackError(f"track file {path}: the last point is {closure:.3g} m from the "
                         "first; a track file describes a closed loop")
    xs, ys = np.append(x, x[0]), np.append(y, y[0])
    weights = 1.0 / np.append(w_right + w_left, w_right[0] + w_left[0])
    tck, u = splprep([xs, ys], w=weights, s=len(data) * smoothing**2, k=5, per=1, quiet=2)
    # the distance of each raw point from the fitted line narrows the track by that much
    fx, fy = splev(u[:-1], tck)
    error = np.hypot(fx - x, fy - y)
    w_right, w_left = w_right - error, w_left - error
    if np.any(np.minimum(w_right, w_left) <= 0):
        raise TrackError(f"track file {path}: the smoothed centre line leaves the track "
                         f"(smoothing={smoothing} is too large for it)")
    dense = np.linspace(0.0, 1.0, 20 * len(data) + 1)
    dx, dy = splev(dense, tck, der=1)
    speed = np.hypot(dx, dy)
    arc = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(dense))])
    length = float(arc[-1])
    m = max(int(np.ceil(length * points_per_meter)), 8)
    s = np.arange(m) * (length / m)
    u_s = np.interp(s, arc, dense)
    xc, yc = splev(u_s, tck)
    d1x, d1y = splev(u_s, tck, der=1)
    d2x, d2y = splev(u_s, tck, der=2)
    heading = np.arctan2(d1y, d1x)
    curvature = (d1x * d2y - d1y * d2x) / (d1x * d1x + d1y * d1y) ** 1.5
    u_raw = np.append(u[:-1], 1.0)
    width_l = np.interp(u_s, u_raw, np.append(w_left, w_left[0]))
    width_r = np.interp(u_s, u_raw, np.append(w_right, w_right[0]))
    return Track(path.stem, s, np.asarray(xc), np.asarray(yc), heading, curvature, width_l,
                 width_r, length, tuple(tck), np.stack([arc, dense]))
