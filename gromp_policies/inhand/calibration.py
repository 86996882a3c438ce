"""Fitting the temporal slip filter of an in-hand pose estimator to validation sequences.

:func:`calibrate_filter` searches the settings of :mod:`gromp_policies.inhand.filter` on a grid
(the ``*_GRID`` constants below) for the lowest mean absolute error of the filtered estimates
over the held frames of a dataset's frame sequences. :func:`gromp_policies.inhand.train.train_ihp`
runs it on the validation split after training; it can also refit the filter of a trained
estimator on other sequences.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gromp_policies.inhand.dataset import InHandDataset
from gromp_policies.inhand.estimator import InHandPoseEstimator
from gromp_policies.inhand.filter import COORD_NAMES, FilterParams, wrap_angle
from gromp_policies.inhand.filter_batch import pad_sequences, run_filters
from gromp_policies.inhand.metrics import reset_prior, sequence_errors, sequence_motion, targets

#: Candidate values of the grid search in :func:`calibrate_filter`.
#: (The largest values make the filter follow each measurement: no worse than single frames.)
PROCESS_STD_GRID = {
    "y": (1e-6, 1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 1e-2),
    "z": (1e-6, 1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 1e-2),
    "theta": tuple(float(v) for v in np.deg2rad([0.001, 0.01, 0.03, 0.1, 0.3, 1.0, 10.0])),
    "spin": tuple(float(v) for v in np.deg2rad([0.001, 0.01, 0.03, 0.1, 0.3, 1.0, 10.0])),
}
MOTION_GAIN_GRID = (0.0, 0.5, 1.0)
SLIP_STD_UNIT = (1e-3, 1e-3, float(np.deg2rad(3.0)), float(np.deg2rad(3.0)))
SLIP_STD_SCALE_GRID = (0.3, 1.0, 3.0)
SLIP_PROB_GRID = (0.0, 0.003, 0.01, 0.03, 0.1)
SLIP_SHEAR_GAIN_GRID = (0.0, 0.1, 0.3, 1.0)
#: Units that make the three coordinates comparable in the calibration objective (1 mm ~ 1 deg).
OBJECTIVE_UNITS = (1e-3, 1e-3, float(np.deg2rad(1.0)), float(np.deg2rad(1.0)))


def calibrate_filter(
    estimator: InHandPoseEstimator,
    dataset: InHandDataset,
    base: FilterParams | None = None,
    use_prior: bool = True,
    use_motion: bool = True,
) -> tuple[FilterParams, dict[str, float]]:
    """Fit the temporal filter to validation sequences by grid search.

    Three passes minimise the mean absolute error of the filtered estimate over the held frames
    (coordinates weighted 1 mm ~ 1 deg, :data:`OBJECTIVE_UNITS`): (1) per coordinate, the stick
    random walk ``q``, the shear-motion gain ``g`` and whether the single-frame measurement is
    used at all (a coordinate tracked better from the prior alone is left unmeasured);
    (2) jointly, the slip branch (``slip_std`` as a multiple of :data:`SLIP_STD_UNIT`,
    ``slip_prob``, ``slip_shear_gain``); (3) ``q`` again with the slip branch on. The prior is
    the dataset's reset distribution (:func:`reset_prior`).

    Returns:
        ``(params, errors)``: the fitted settings and the validation errors with them.
    """
    base = (base or estimator.filter_params).replace(enabled=True)
    if dataset.steps is None or dataset.groups is None:
        raise ValueError("calibrate_filter needs frame sequences (groups and steps)")
    truth = targets(estimator, dataset)
    n = estimator.dims
    prior = reset_prior(dataset, truth) if use_prior else None
    if prior is not None:
        base = base.replace(prior_mean=tuple(prior[0]), prior_std=tuple(prior[1]))
    frames = estimator.predict_frames(dataset.images, dataset.shear)
    z, s = frames
    held = np.ones(len(dataset), bool) if dataset.valid is None else dataset.valid
    use = use_motion and dataset.shear is not None
    motion = sequence_motion(dataset, n == 4) if use else None
    seqs = dataset.sequences()
    units = np.asarray(OBJECTIVE_UNITS[:n])
    # Every sequence filtered in lock step (bit for bit the per-sequence filter); the error
    # rows are gathered sequence by sequence, held frames in step order, as one concatenation.
    z_pad, valid = pad_sequences(z, seqs)
    lengths = valid.sum(axis=1)
    s_pad, _ = pad_sequences(s, seqs)
    u_pad = None if motion is None else pad_sequences(motion, seqs)[0]
    rows = [(i, np.flatnonzero(held[idx])) for i, idx in enumerate(seqs)]
    seq_of = np.concatenate([np.full(len(t), i) for i, t in rows])
    step_of = np.concatenate([t for _, t in rows])
    truth_rows = np.concatenate([truth[idx][held[idx]] for idx in seqs])

    def errors(params: FilterParams) -> NDArray[np.float64]:
        m, _ = run_filters(params, z_pad, s_pad, u_pad, lengths)
        e = m[seq_of, step_of] - truth_rows
        e[:, 2:] = wrap_angle(e[:, 2:])
        return np.abs(e).mean(axis=0) / units

    def with_dim(params: FilterParams, name: str, dim: int, value: Any) -> FilterParams:
        vals = list(getattr(params, name))
        vals[dim] = value
        return params.replace(**{name: tuple(vals)})

    def tune_stick(params: FilterParams) -> FilterParams:
        for dim, name in enumerate(COORD_NAMES[:n]):
            best = (math.inf, params)
            for meas in [True, False] if prior is not None else [True]:
                for q in PROCESS_STD_GRID[name]:
                    for g in MOTION_GAIN_GRID if motion is not None else (0.0,):
                        trial = with_dim(params, "measure", dim, meas)
                        trial = with_dim(trial, "process_std", dim, q)
                        trial = with_dim(trial, "motion_gain", dim, g)
                        err = float(errors(trial)[dim])
                        if err < best[0]:
                            best = (err, trial)
            params = best[1]
        return params

    params = tune_stick(base.replace(slip_prob=0.0, slip_shear_gain=0.0))
    best = (float(errors(params).sum()), params)
    gains = SLIP_SHEAR_GAIN_GRID if motion is not None else (0.0,)
    for scale in SLIP_STD_SCALE_GRID:
        for prob in SLIP_PROB_GRID:
            for c in gains:
                if prob == 0.0 and c == 0.0:
                    continue
                trial = params.replace(
                    slip_std=tuple(scale * np.asarray(SLIP_STD_UNIT[:n])),
                    slip_prob=prob,
                    slip_shear_gain=c,
                )
                err = float(errors(trial).sum())
                if err < best[0]:
                    best = (err, trial)
    params = best[1]
    if params.slip_prob > 0 or params.slip_shear_gain > 0:
        params = tune_stick(params)
    return params, sequence_errors(estimator, dataset, params, frames)
