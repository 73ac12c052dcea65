"""The clearance pairs as mapped, compiled per-pair functions (nlp PAIR_MODE "map") are the same NLP
as the pairs written out in SX ("inline"): values, derivatives and the optimum of a corridor replan."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from swarmpilot.planning import nlp as nlpmod

MISSIONS = Path(__file__).resolve().parents[3] / "config" / "missions"
#: two control steps, two planning steps of three samples (every pair kind), two pairs per sample,
#: three faces
LAYOUT = nlpmod.Layout(2, 2, 2, 3, 2, 3, curv=True)  # every constraint group


def _point(lay: nlpmod.Layout, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A random (x, p, lam_g) with every pair kind, active and inactive pairs, segments on and off."""
    rng = np.random.default_rng(seed)
    ns, S, K, F = lay.n_steps, lay.n_samples, lay.k_pairs, lay.n_faces
    W = np.column_stack([rng.uniform(-0.2, 0.2, ns), rng.uniform(0.1, 0.8, ns), rng.uniform(-0.5, 0.5, ns),
                         rng.uniform(-0.4, 0.4, ns)])
    X = rng.normal(size=(ns, nlpmod.NX))
    x = nlpmod.pack_x(lay, W, X, rng.uniform(0.2, 1.0, lay.n_plan), 0.9)
    normals = rng.normal(size=(S * K, F, 3))
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    blk = np.concatenate([normals, rng.uniform(-2.0, 2.0, (S * K, F, 1))], axis=2)
    blk[::5, -1] = [0.0, 0.0, 0.0, nlpmod.PAD_OFFSET]  # some padded faces
    vals = {"x0": rng.normal(size=4), "v_now": 0.3, "r_mig": 0.6, "r_min": 0.5, "a_max": 0.5, "dt": 0.25,
            "target": rng.normal(size=3), "r_target": 0.4, "r_a": 0.3, "r_s": 0.6, "w_obs": 2.0,
            "c_osc": 0.5, "w_omega": 0.1, "w_lam": 200.0,
            "pair_fol": np.column_stack([rng.uniform(0.3, 1.0, S * K), rng.uniform(-0.5, 0.5, S * K),
                                         rng.uniform(0.0, 0.4, S * K)]),
            "pair_obs": blk, "pair_act": rng.integers(0, 2, S * K), "seg_on": rng.integers(0, 2, S),
            "pair_ref": rng.uniform(-1.0, 1.0, S * K), "turn_on": rng.integers(0, 2, ns),
            "om_now": 0.2, "dkappa": rng.uniform(0.2, 0.6, ns), "restart_on": rng.integers(0, 2, ns),
            "g_rest": 16.0}
    p = nlpmod.pack_params(lay, vals)
    n_g = len(nlpmod._Core(lay).lbg) + S * K
    return x, p, rng.normal(size=n_g)


def _evaluate(nlp: nlpmod.Nlp, x, p, lam_g) -> dict[str, np.ndarray]:
    s = nlp.solver
    return {"f": np.asarray(s.get_function("nlp_f")(x, p)),
            "g": np.asarray(s.get_function("nlp_g")(x, p)),
            "grad_f": np.asarray(s.get_function("nlp_grad_f")(x, p)[1]),
            "jac_g": np.asarray(ca.densify(s.get_function("nlp_jac_g")(x, p)[1])),
            "hess_l": np.asarray(ca.densify(s.get_function("nlp_hess_l")(x, p, 0.7, lam_g))),
            "cost": np.asarray(nlp.cost_fn(x, p))}


def _assert_same_problem(a: nlpmod.Nlp, b: nlpmod.Nlp, seeds=(0, 1, 2)) -> None:
    for name in ("nlp_jac_g", "nlp_hess_l"):
        fa, fb = a.solver.get_function(name), b.solver.get_function(name)
        assert fa.sparsity_out(fa.n_out() - 1) == fb.sparsity_out(fb.n_out() - 1), name
    np.testing.assert_array_equal(a.lbg, b.lbg)
    np.testing.assert_array_equal(a.ubg, b.ubg)
    for seed in seeds:
        ea, eb = _evaluate(a, *_point(a.layout, seed)), _evaluate(b, *_point(b.layout, seed))
        for key in ea:
            scale = max(1.0, float(np.max(np.abs(ea[key]))))
            np.testing.assert_allclose(eb[key], ea[key], rtol=0, atol=1e-11 * scale, err_msg=key)


@pytest.fixture(scope="module")
def inline_nlp() -> nlpmod.Nlp:
    return nlpmod.build(LAYOUT, 50.0, pairs="inline")


def test_mapped_pairs_give_the_inline_values_derivatives_and_sparsity(inline_nlp, tmp_path, monkeypatch):
    monkeypatch.setenv(nlpmod.JIT_CACHE_ENV, str(tmp_path))
    mapped = nlpmod.build(LAYOUT, 50.0, pairs="map")
    assert list(tmp_path.glob("pairs_*.so")), "the pair functions were compiled into the cache"
    _assert_same_problem(inline_nlp, mapped)
    again = nlpmod.build(LAYOUT, 50.0, pairs="map")  # from the cache: no second library
    assert len(list(tmp_path.glob("pairs_*.so"))) == 1
    _assert_same_problem(inline_nlp, again, seeds=(3,))


def test_a_failing_compiler_falls_back_to_the_uncompiled_pair_functions(inline_nlp, tmp_path, monkeypatch):
    monkeypatch.setenv(nlpmod.JIT_CACHE_ENV, str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    mapped = nlpmod.build(LAYOUT, 50.0, pairs="map")
    assert not list(tmp_path.glob("*.so"))
    _assert_same_problem(inline_nlp, mapped, seeds=(4,))


def test_an_unknown_pair_mode_is_refused():
    with pytest.raises(ValueError, match="pairs"):
        nlpmod.build(LAYOUT, 50.0, pairs="fast")


@pytest.mark.slow  # two cold corridor builds and solves
def test_a_corridor_replan_reaches_the_same_optimum_with_either_formulation(monkeypatch):
    from swarmpilot.config import load_mission
    from swarmpilot.formation import migrate, straight_slots_map_m
    from swarmpilot.planning import LeaderState, Planner
    from swarmpilot.planning import planner as planner_mod

    m = load_mission(MISSIONS / "corridor.yaml")
    slots = straight_slots_map_m(m.formation, m.start_pos_m, m.start_yaw_rad)
    lead, shape = migrate(slots, m.formation.ids, float(m.start_pos_m[2]), m.start_yaw_rad,
                          m.planner.migration_eps_m, m.formation.vehicle_radius_m, name=m.formation.name,
                          min_separation_m=m.formation.min_separation_m)
    obs = [o.polytope for o in m.world.obstacles if not o.hidden]
    leader = LeaderState(np.asarray(lead, float).reshape(3), m.start_yaw_rad)
    plans, nlps = {}, {}
    for mode in ("inline", "map"):
        monkeypatch.setattr(nlpmod, "PAIR_MODE", mode)
        planner_mod.clear_nlp_cache()
        pl = Planner(m.planner, shape, m.world.bounds.min_m, m.world.bounds.max_m)
        plans[mode] = pl.replan(0.0, leader, obs, m.target_pos_m, m.target_radius_m, follower_pos_map_m=slots)
        nlps[mode] = planner_mod.cached_nlps()[0]
    planner_mod.clear_nlp_cache()
    a, b = plans["inline"], plans["map"]
    assert a.ok and b.ok
    assert (a.n_maneuvers, a.iterations) == (b.n_maneuvers, b.iterations)
    # relative as well: x holds positions of up to 10 m, and the obstacle penalty's time weight
    # (a product with the step duration) moves the optimum by rounding alone by 1.2e-8 at 2.1 m
    np.testing.assert_allclose(b.solver_state.x, a.solver_state.x, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(b.t_end_s, a.t_end_s, rtol=0, atol=1e-8)  # the sum of the deltas
    st = a.solver_state
    ca_, cb = np.asarray(nlps["inline"].cost_fn(st.x, st.p)), np.asarray(nlps["map"].cost_fn(st.x, st.p))
    np.testing.assert_allclose(cb, ca_, rtol=1e-12, atol=1e-12)
