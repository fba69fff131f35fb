"""A block solver's state renewed without building it again (`BlockNLP.renew`): a renewed solver
solves as a new one does, to the bit, and the calls through its `FunctionBuffer` give what
CasADi's own `Function.call` gives."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from sar_viz.mission import Mission
from sar_viz.planner.mpc import pool as pool_mod
from sar_viz.planner.mpc.block import MAX_RENEWALS, BlockNLP
from sar_viz.planner.mpc.pool import BlockSolvers, SolveJob
from sar_viz.scenario import load_scenario


@pytest.fixture(scope="module")
def recorded() -> tuple[Mission, list[SolveJob]]:
    """Every block solve of 40 steps of large_team (pairs form and split), in order."""
    mission = Mission(load_scenario("large_team"), seed=3)
    jobs: list[SolveJob] = []
    real = pool_mod.solve_block

    def recording(nlp: BlockNLP, job: SolveJob) -> pool_mod.SolveOutcome:
        jobs.append(job)
        return real(nlp, job)

    pool_mod.solve_block = recording
    try:
        for _ in range(40):
            mission.step()
    finally:
        pool_mod.solve_block = real
    return mission, jobs


def _new(mission: Mission, shape: tuple[int, int]) -> BlockNLP:
    mpc = mission.planner.mpc
    return BlockNLP(*shape, mpc.models, mpc.solver)


def _solve(nlp: BlockNLP, job: SolveJob) -> SimpleNamespace:
    return nlp.solve(job.w0, job.lam_x0, job.lam_g0, job.p, job.ubg)


def _same(a: SimpleNamespace, b: SimpleNamespace) -> bool:
    return (all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("w", "g", "lam_x", "lam_g"))
            and (a.status, a.iterations) == (b.status, b.iterations))


def test_the_buffered_solves_equal_casadis_own_calls(recorded):
    """The same sequence of a shape's problems, one solver called through its buffer and
    another through `Function.call` (CasADi's DM in and out): the same iterates and stats."""
    mission, jobs = recorded
    shape = max({j.shape for j in jobs}, key=lambda s: sum(j.shape == s for j in jobs))
    sequence = [j for j in jobs if j.shape == shape][:60]
    buffered, called = _new(mission, shape), _new(mission, shape)
    for job in sequence:
        got = _solve(buffered, job)
        sol = called.solver(x0=job.w0, p=job.p, lbx=called.lbw, ubx=called.ubw, lbg=called.lbg,
                            ubg=job.ubg, lam_x0=job.lam_x0, lam_g0=job.lam_g0)
        for key, mine in (("x", got.w), ("g", got.g), ("lam_x", got.lam_x),
                          ("lam_g", got.lam_g)):
            assert np.array_equal(np.asarray(sol[key]).ravel(), mine), key
        assert called.solver.stats()["iter_count"] == got.iterations


def test_a_renewed_solver_solves_as_a_new_one(recorded):
    """After half of a shape's problems, a renewed solver's next solve equals a new solver's,
    to the bit, on each of the next problems. (A solver that is not renewed solves these the
    same too: FATROP's state shows only rarely; `test_mission.py`'s reset test, large_area
    reset after 150 steps, is the one that tells them apart, and it fails if `renew` does
    nothing.)"""
    mission, jobs = recorded
    for shape in sorted({j.shape for j in jobs}):
        sequence = [j for j in jobs if j.shape == shape]
        history, probes = sequence[: len(sequence) // 2], sequence[len(sequence) // 2:][:4]
        for probe in probes:
            renewed = _new(mission, shape)
            for job in history:
                _solve(renewed, job)
            assert renewed.renew()
            assert _same(_solve(renewed, probe), _solve(_new(mission, shape), probe)), shape


def test_the_solvers_are_built_again_after_max_renewals(recorded):
    mission, _ = recorded
    mpc = mission.planner.mpc
    solvers = BlockSolvers(mpc.models, mpc.solver, {})
    first = solvers((1, 0))
    for _ in range(MAX_RENEWALS):
        solvers.fresh([(1, 0)])
        assert solvers((1, 0)) is first
    solvers.fresh([(1, 0)])
    assert solvers((1, 0)) is not first
    assert solvers.builds[(1, 0)] == 2


def test_wrong_input_sizes_are_refused_before_the_solver_reads_them(recorded):
    mission, jobs = recorded
    job = jobs[0]
    nlp = _new(mission, job.shape)
    with pytest.raises(ValueError, match="input sizes"):
        nlp.solve(job.w0[:-1], job.lam_x0, job.lam_g0, job.p, job.ubg)


def test_a_buffered_call_gives_what_casadis_call_gives_structural_zeros_included():
    import casadi as ca

    from sar_viz.planner.mpc.buffered import BufferedCall

    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
    # outputs with structural zeros, a scalar, and an empty one (a block without bipeds)
    fn = ca.Function("f", [x, p], [ca.vertcat(x[0] * p[1], 0, ca.sin(x[2])), ca.dot(x, x),
                                   ca.SX.zeros(0)])
    call = BufferedCall(fn)
    rng = np.random.default_rng(0)
    for _ in range(5):
        xv, pv = rng.normal(size=3), rng.normal(size=2)
        want = [np.asarray(v).ravel() for v in fn(xv, pv)]
        got = call(xv, pv)
        assert [g.shape for g in got] == [w.shape for w in want]
        assert all(np.array_equal(g, w) for g, w in zip(got, want, strict=True))
    with pytest.raises(ValueError, match="input sizes"):
        call(np.zeros(2), np.zeros(2))


def test_blocks_of_one_layout_keep_buffers_of_their_own(recorded):
    """A layout is shared by every mission of a process (`BlockLayout.cached`) and missions may
    step in different threads (the server builds one while another steps); a buffer holds the
    pointers of the call under way, so each block has its own."""
    mission, jobs = recorded
    a, b = _new(mission, jobs[0].shape), _new(mission, jobs[0].shape)
    assert a.terms_fn is b.terms_fn
    assert a.terms_call is not b.terms_call and a._call is not b._call
