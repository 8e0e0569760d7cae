"""The project's method: robust rail-line track, robust GCV P-spline, complete machine model, the machine's count.

Each hip is fitted on its own rail line in image space (:func:`~estimation.displacement.rail_displacement`),
the fits merged by their information, smoothed by :func:`~estimation.smoothing.spline_track` (in blocks where
the recording is long: :mod:`~estimation.blockwise`); force is
:func:`~estimation.force.machine_force` (eq. 3 completed with the stack's inertia, friction and the
moving share of the body); repetitions are the machine's rule on the smoothed track. ``docs/methods.md`` gives what
each step buys.
"""

from __future__ import annotations

import numpy as np

from ..blockwise import blockwise_spline_track
from ..calibrate import PEAK_EDGE_S
from ..displacement import RailFit, merge_rail_fits, rail_displacement
from ..followers import follower_on_track, residual_scale_px
from ..force import machine_force
from ..geometry import undistort_points
from ..io import TrialData
from ..kinematics import (
    MIN_FRAMES,
    TrackEstimate,
    joint_pixels,
    point_cloud,
    stereo_frames,
    too_few_frames,
    trajectories,
    usable_views,
)
from ..machine import Machine
from ..rail_depth import RailDepth, rail_depth
from ..rail_orientation import still_point
from ..repetitions import count_repetitions
from ..side_swaps import with_sides_restored
from ..smoothing import Track
from ..still_reference import fast_motion, shared_part, still_reference
from .base import Method

#: Half-width of the band around the mean that a crossing must clear, in standard errors of the
#: smoothed track: its own noise is not a repetition. Chosen on the tuning family's 505-test cohort
#: (docs/methods.md): 0.5 with a 2-mm floor counts 98.56 % right, 1 with a 5-mm floor 98.29 %.
COUNT_BAND_SE = 0.5
#: ... and at least this much (m): the smoothed track's own wobble on a slow stretch.
COUNT_BAND_MIN_M = 0.002
#: A track whose 1-99 % range spans fewer standard errors than this is a still sled, and its
#: crossings are the smoother's noise: still sleds with 1.5-8 px of keypoint jitter span 1.6-5.4,
#: and without this rule a band of 0.5-1 standard error let them count 1-3 repetitions; every trial
#: of the tuning family's 505-test cohort spans 42 or more (docs/methods.md).
STILL_RANGE_SE = 12.0
#: Keypoints besides the hips that may ride the sled: the shoulders lie against the backrest, which
#: moves with the seat. Each joins the hips' track only where it follows it
#: (:func:`~estimation.followers.follows_track`).
RIDERS = ("shoulder_left", "shoulder_right")


class DefaultMethod(Method):
    name = "default"
    fits_machine = True
    peak_edge_s = PEAK_EDGE_S

    def track(self, data: TrialData, window: tuple[float, float]) -> TrackEstimate:
        """Rail-line fit per keypoint (each hip on its own for ``hip_mid``), merged, then the P-spline.

        Fitting each hip on its own instead of their midpoint keeps the frames where one hip is
        missed and weights the far, noisier hip less (3.8 % instead of 4.0 % displacement NRMSE,
        6.6 % instead of 6.9 % force NRMSE on 30 trials of the seed-2018 small cohort). The image
        motion the views share (:mod:`~estimation.still_reference`, read off the working foot) is
        taken out of the keypoints when the views then agree better: a lower median reprojection
        residual over every observation of the fits. For ``hip_mid``, each shoulder that follows the
        hips' track (it lies against the backrest) joins the merge with what it sees within a second.
        Frames a detector labelled mirror-wise are swapped back first (:mod:`~estimation.side_swaps`).
        """
        data, mirrored = with_sides_restored(data)
        joints, riders = (
            (("hip_left", "hip_right"), RIDERS) if data.trial.joint == "hip_mid" else ((data.trial.joint,), ())
        )
        observed = {joint: joint_pixels(data, joint) for joint in (*joints, *riders)}
        frames = {joint: stereo_frames(*observed[joint]) for joint in observed}
        fitted = [joint for joint in joints if frames[joint] >= MIN_FRAMES]
        if not fitted:
            raise too_few_frames(data, max(frames[joint] for joint in joints))
        still = self._working_foot(data)
        foot = _foot_place(data.cameras, still)
        fits, correction, references = self._steady_fits(
            data, {joint: observed[joint] for joint in fitted}, still, foot
        )
        candidates = {j: observed[j] for j in riders if frames[j] >= MIN_FRAMES}
        position, information = self._merged(data, fits, candidates, correction, foot)
        removed = None if correction is None else round(float(np.sqrt(np.mean(np.sum(correction**2, axis=2)))), 2)
        times = data.keypoints.times
        track = blockwise_spline_track(times, position, information, window=window, zero_at=float(times[0]))
        inlier_res = np.concatenate([f.residual_px[f.inliers] for f in fits])
        rms = float(np.sqrt(np.mean(inlier_res**2))) if inlier_res.size else None
        geometry = {
            "points_m": point_cloud(fits[0].points),
            "line": {"origin_m": fits[0].origin.round(4).tolist(), "direction": fits[0].direction.round(6).tolist()},
            "trajectories": trajectories(times, {j: f.points for j, f in zip(fitted, fits, strict=True)}),
        }
        depth = _rail_depth(data, fits, still)
        used = np.isfinite(position) & (information > 0)
        return TrackEstimate(
            track, used, rms, geometry, removed, depth, still_joints=references, mirrored_frames=mirrored
        )

    @staticmethod
    def _working_foot(data: TrialData) -> tuple[np.ndarray, np.ndarray] | None:
        """The working foot's pixels and confidence (it stands still on its plate), unless it is the tracked joint."""
        joint = f"ankle_{data.trial.leg}"
        return None if data.trial.joint == joint else joint_pixels(data, joint)

    @staticmethod
    def _resting_foot(data: TrialData) -> dict[str, np.ndarray]:
        """The other foot's pixels, a candidate still reference (it may stand on the floor), unless tracked."""
        joint = f"ankle_{'right' if data.trial.leg == 'left' else 'left'}"
        return {} if data.trial.joint == joint else {joint: joint_pixels(data, joint)[0]}

    @staticmethod
    def _rail_fits(
        cameras: list, observed: dict[str, tuple[np.ndarray, np.ndarray]], foot: np.ndarray | None
    ) -> list[RailFit]:
        fits = []
        for pixels, conf in observed.values():
            fits.append(rail_displacement(cameras, _normalised(cameras, pixels), conf, extends_from=foot))
        return fits

    @classmethod
    def _steady_fits(
        cls,
        data: TrialData,
        observed: dict[str, tuple[np.ndarray, np.ndarray]],
        still: tuple[np.ndarray, np.ndarray] | None,
        foot: np.ndarray | None,
    ) -> tuple[list[RailFit], np.ndarray | None, tuple[str, ...]]:
        """The rail fits, with the views' shared image motion taken out where the views then agree better.

        The foot's slow motion, scaled per view by the share the hips' residuals have in common with
        it (:func:`~estimation.still_reference.shared_part`), is one correction; that plus the foot's
        fast motion scaled the same way, measured on the slowly corrected fits, is the other. Of the
        plain fits and the two corrections, the one with the lowest median reprojection residual is
        kept; none where the foot is the tracked joint (``still`` is ``None``). The resting foot joins
        the working foot's reading where it stands still too (:func:`~estimation.still_reference.still_reference`).
        Returns the fits, the motion taken out (``None`` where none was) and the joints it was read off.
        """
        fits = cls._rail_fits(data.cameras, observed, foot)
        if still is None:
            return fits, None, ()
        times, tracked = data.keypoints.times, next(iter(observed.values()))[0]
        feet = {f"ankle_{data.trial.leg}": still[0]} | cls._resting_foot(data)
        reference = still_reference(times, list(feet.values()), tracked)
        if reference is None:
            return fits, None, ()
        slow = reference.motion
        steady = cls._shared_part(data, observed, fits, slow, 0.0)
        corrected = cls._corrected_fits(data, observed, steady, foot)
        both = steady + cls._shared_part(data, observed, corrected, fast_motion(reference.pixels, slow), steady)
        candidates = [(fits, None), (corrected, steady), (cls._corrected_fits(data, observed, both, foot), both)]
        chosen, correction = min(candidates, key=lambda candidate: _median_residual(candidate[0]))
        names = tuple(list(feet)[k] for k in reference.kept)
        return chosen, correction, (() if correction is None else names)

    @staticmethod
    def _shared_part(
        data: TrialData,
        observed: dict[str, tuple[np.ndarray, np.ndarray]],
        fits: list[RailFit],
        motion: np.ndarray,
        removed: np.ndarray | float,
    ) -> np.ndarray:
        """``motion`` as far as the fits' residuals share it (``removed``: what their pixels already had taken out)."""
        pairs = [
            fit.pixel_residuals(data.cameras, pixels - removed)
            for fit, (pixels, _) in zip(fits, observed.values(), strict=True)
        ]
        return shared_part(motion, [residual for residual, _ in pairs], [across for _, across in pairs])

    @classmethod
    def _corrected_fits(
        cls,
        data: TrialData,
        observed: dict[str, tuple[np.ndarray, np.ndarray]],
        motion: np.ndarray,
        foot: np.ndarray | None,
    ) -> list[RailFit]:
        return cls._rail_fits(
            data.cameras, {joint: (pixels - motion, conf) for joint, (pixels, conf) in observed.items()}, foot
        )

    @classmethod
    def _merged(
        cls,
        data: TrialData,
        fits: list[RailFit],
        riders: dict[str, tuple[np.ndarray, np.ndarray]],
        correction: np.ndarray | None,
        foot: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The hips' fits merged, then again with the riders that follow them (corrected as the hips were)."""
        position, information = merge_rail_fits(fits)
        moved = 0.0 if correction is None else correction
        steadied = {joint: (pixels - moved, conf) for joint, (pixels, conf) in riders.items()}
        scale = float(np.median([residual_scale_px(fit) for fit in fits]))
        found = (
            follower_on_track(fit, position, fits[0].direction, data.keypoints.times, track_scale_px=scale)
            for fit in cls._rail_fits(data.cameras, steadied, foot)
        )
        followers = [follower for follower in found if follower is not None]
        return merge_rail_fits([*fits, *followers]) if followers else (position, information)

    def force(self, track: Track, *, machine: Machine, patient_mass_kg: float, weight_mass_kg: float) -> np.ndarray:
        return machine_force(
            track.acceleration_mps2,
            track.velocity_mps,
            machine=machine,
            patient_mass_kg=patient_mass_kg,
            weight_mass_kg=weight_mass_kg,
        )

    def count(self, track: Track) -> int:
        low, high = np.nanpercentile(track.smoothed_m, [1, 99])
        if high - low < STILL_RANGE_SE * track.standard_error_m:
            return 0
        band = max(COUNT_BAND_SE * track.standard_error_m, COUNT_BAND_MIN_M)
        return count_repetitions(track.smoothed_m, hysteresis_m=band)


def _rail_depth(data: TrialData, fits: list[RailFit], still: tuple[np.ndarray, np.ndarray] | None) -> RailDepth | None:
    """Both hips' rail depth and its standard error from the working foot's drift.

    None without the foot or without both hips' fits: the trials of a machine compare like with like.
    """
    if still is None or len(fits) != 2:
        return None
    lines = [(fit.origin, fit.direction) for fit in fits]
    seen = np.where(usable_views(*still)[..., None], still[0], np.nan)
    return rail_depth(data.cameras, lines, data.keypoints.times, seen)


def _foot_place(cameras: list, still: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray | None:
    """The working foot's place on its plate (world frame), ``None`` where it is not read or unseen.

    The rail fits point away from it (:func:`~estimation.displacement.rail_displacement`): on the
    held-out family at 8 Hz one trial of 505 had its first 1.5 s of frames dropped, the rule of the
    start read its hips backwards, and its displacement error was 204 %.
    """
    return None if still is None else still_point(cameras, _normalised(cameras, still[0]), still[1])


def _normalised(cameras: list, pixels: np.ndarray) -> np.ndarray:
    """Each view's pixels ``(n_views, n, 2)`` undistorted to normalised image coordinates."""
    return np.stack([undistort_points(c, pixels[v]) for v, c in enumerate(cameras)])


def _median_residual(fits: list[RailFit]) -> float:
    """Median reprojection residual (px) over every observation of the fits, inliers or not."""
    return float(np.nanmedian(np.concatenate([f.residual_px.ravel() for f in fits])))
