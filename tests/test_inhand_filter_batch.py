"""The online and the batched slip filter against a scalar reference: bit for bit on every
branch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gromp_policies.inhand.filter import FilterParams, run_filter
from gromp_policies.inhand.filter_batch import pad_sequences, run_filters
from tests.reference.slip_filter import reference_run_filter

_PRIOR = dict(prior_mean=(0.0, 0.01, 0.05, 0.3), prior_std=(2e-3, 2e-3, 0.05, 0.5))

PARAMS = {
    "disabled": FilterParams(enabled=False, dims=4, meas_std_scale=(1.1, 0.9, 1.0, 1.3)),
    "stick, no prior": FilterParams(process_std=(1e-4, 3e-5, 1e-3), motion_gain=(0.5, 1, 0)),
    "stick, prior, unmeasured spin": FilterParams(
        dims=4,
        **_PRIOR,
        measure=(True, True, True, False),
        motion_gain=(1.0, 0.0, 0.5, 1.0),
        motion_std=(0.1, 0.0, 0.2, 0.0),
        spin_period=math.pi / 3,
    ),
    "slip by probability": FilterParams(
        process_std=(1e-5, 1e-5, 1e-4), slip_std=(3e-3, 3e-3, 0.15), slip_prob=0.03
    ),
    "slip by shear, prior, hex periods": FilterParams(
        dims=4,
        **_PRIOR,
        slip_std=(1e-3, 3e-3, 0.05, 0.2),
        slip_prob=0.003,
        slip_shear_gain=0.3,
        motion_gain=(1.0, 1.0, 1.0, 0.5),
        meas_std_floor=(1e-4, 0.0, 0.0, 1e-3),
        theta_period=math.pi / 3,
        spin_period=math.pi / 3,
    ),
    "certain slip": FilterParams(slip_std=(1e-3, 1e-3, 0.05), slip_prob=1.0),
}


def _sequences(dims: int, seed: int = 0):
    """Random tracks of unequal length with jumps, large shear motion, an infinite std."""
    rng = np.random.default_rng(seed)
    lengths = [1, 2, 17, 40, 9, 33]
    n = sum(lengths)
    z = np.cumsum(rng.normal(0, [2e-4, 2e-4, 0.01, 0.05][:dims], (n, dims)), axis=0)
    z[rng.random(n) < 0.05] += rng.normal(0, [3e-3, 3e-3, 0.2, 1.0][:dims], dims)
    s = rng.uniform(1e-4, 5e-4, (n, dims)) * [1, 1, 20, 100][:dims]
    s[7, 1] = np.inf  # a coordinate the network cannot read at one frame
    u = rng.normal(0, [3e-5, 3e-5, 8e-4, 8e-4][:dims], (n, dims))
    order = rng.permutation(n)  # sequences are index sets, not contiguous runs
    seqs, start = [], 0
    for length in lengths:
        seqs.append(np.sort(order[start : start + length]))
        start += length
    return z, s, u, seqs


@pytest.mark.parametrize("name", list(PARAMS))
@pytest.mark.parametrize("with_motion", [True, False])
@pytest.mark.parametrize("with_lengths", [True, False])
def test_online_and_batched_tracks_equal_the_scalar_reference_bit_for_bit(
    name, with_motion, with_lengths
):
    params = PARAMS[name]
    z, s, u, seqs = _sequences(params.dims)
    u = u if with_motion else None
    z_pad, valid = pad_sequences(z, seqs)
    s_pad, _ = pad_sequences(s, seqs)
    u_pad = None if u is None else pad_sequences(u, seqs)[0]
    lengths = valid.sum(axis=1) if with_lengths else None
    means, stds = run_filters(params, z_pad, s_pad, u_pad, lengths)
    assert means.shape == stds.shape == z_pad.shape
    for i, idx in enumerate(seqs):
        m, sd = run_filter(params, z[idx], s[idx], None if u is None else u[idx])
        m_ref, sd_ref = reference_run_filter(params, z[idx], s[idx], None if u is None else u[idx])
        np.testing.assert_array_equal(m, m_ref)
        np.testing.assert_array_equal(sd, sd_ref)
        assert valid[i].sum() == len(idx)
        np.testing.assert_array_equal(means[i, : len(idx)], m)
        np.testing.assert_array_equal(stds[i, : len(idx)], sd)
        if with_lengths:  # nothing is reported past a sequence's end
            assert np.isnan(means[i, len(idx) :]).all() and np.isnan(stds[i, len(idx) :]).all()


def test_the_slip_branch_is_exercised():
    params = PARAMS["slip by shear, prior, hex periods"]
    z, s, u, seqs = _sequences(params.dims)
    stick = params.replace(slip_prob=0.0, slip_shear_gain=0.0)
    args = [pad_sequences(a, seqs)[0] for a in (z, s, u)]
    assert not np.array_equal(run_filters(params, *args)[0], run_filters(stick, *args)[0])


def test_padding_repeats_the_last_row_and_marks_it():
    values = np.arange(10.0).reshape(5, 2)
    out, valid = pad_sequences(values, [np.array([3, 1]), np.array([0, 2, 4])])
    np.testing.assert_array_equal(out[0], [[6, 7], [2, 3], [2, 3]])
    np.testing.assert_array_equal(valid, [[True, True, False], [True, True, True]])


def test_bad_shapes_are_refused_with_the_shapes():
    p = FilterParams()
    with pytest.raises(ValueError, match=r"\(S, T, 3\)"):
        run_filters(p, np.zeros((4, 3)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="motion must be"):
        run_filters(p, np.zeros((2, 4, 3)), np.ones((2, 4, 3)), np.zeros((2, 3, 3)))
    with pytest.raises(ValueError, match=r"lengths must be 2 values in \[1, 4\]"):
        run_filters(p, np.zeros((2, 4, 3)), np.ones((2, 4, 3)), lengths=[4, 5])
    with pytest.raises(ValueError, match="at least one frame"):
        pad_sequences(np.zeros((3, 3)), [np.array([0]), np.array([], int)])
    with pytest.raises(ValueError, match="no sequences"):
        pad_sequences(np.zeros((3, 3)), [])
