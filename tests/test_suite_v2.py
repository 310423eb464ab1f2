"""Suite v2: its sets, resumable chunks, the fused shield, the privileged orbit reference."""

from __future__ import annotations

import csv
import dataclasses
import io

import numpy as np
import pytest
import torch

from bearingrl import EnvConfig, RadiolocationEnv, cli
from bearingrl.evaluation import evaluator as evaluate_module
from bearingrl.evaluation.compare import run_comparison
from bearingrl.evaluation.eval_set import EvalSet, chunk_seeds, load_eval_set
from bearingrl.evaluation.evaluator import evaluate
from bearingrl.evaluation.policy_spec import prepare_policy
from bearingrl.evaluation.suite import SUITES, V2_WORLDS, load_suite
from bearingrl.policies import GreedyPolicy, OrbitReference, make_planner

TINY = EnvConfig(n_particles=200, bins=20, obs_bins=10, horizon=25, backend="fused")


def test_suite_v2_has_a_test_and_a_validation_set_per_world_with_their_own_seeds():
    test, val = load_suite(suite="suite-v2"), load_suite(suite="suite-v2-val")
    assert [s.name for s in test] == [f"v2_{w}" for w in V2_WORLDS] == list(SUITES["suite-v2"])
    assert all(s.role == "test" and s.episodes >= 2000 for s in test)
    assert all(s.role == "validation" and s.episodes >= 1000 for s in val)
    seeds = [s.seed for s in test + val] + [s.seed for s in load_suite()]
    assert len(set(seeds)) == len(seeds)  # no two sets share episodes, nor with v1's suite
    for t, v in zip(test, val):
        assert t.env == v.env and t.env.backend == "fused" and t.chunk_policy_seeds
    assert test[0].env == dataclasses.replace(EnvConfig(), backend="fused")  # the default world
    assert test[3].env.sensor == "front_back" and test[1].env.sigma_deg == 10.0 and test[2].env.target_speed_mps == 2.5
    with pytest.raises(ValueError, match="unknown suite"):
        load_suite(suite="suite-v3")


def test_the_second_front_back_test_set_is_the_same_world_on_episodes_of_its_own():
    from bearingrl.evaluation.eval_set import world_name

    first, second = load_eval_set("v2_front_back"), load_eval_set("v2b_front_back")
    assert second.role == "test" and second.env == first.env and second.episodes == first.episodes
    assert (second.chunk_size, second.burn_in_steps, second.chunk_policy_seeds) == (
        first.chunk_size,
        first.burn_in_steps,
        first.chunk_policy_seeds,
    )
    others = [s.seed for s in load_suite(suite="suite-v2") + load_suite(suite="suite-v2-val") + load_suite()]
    assert second.seed not in others
    assert world_name("v2b_front_back") == world_name("v2_front_back") == "front_back"
    from bearingrl.evaluation.eval_set import is_test_set

    assert [is_test_set(n) for n in ("v2_fast", "v2b_front_back", "v2val_fast", "v1", "front_back")] == [
        True,
        True,
        False,
        False,
        False,
    ]
    assert [s.name for s in load_suite(suite="suite-v2b")] == ["v2b_front_back"]


def test_the_third_front_back_test_set_is_the_same_world_on_episodes_of_its_own():
    from bearingrl.evaluation.eval_set import is_test_set, world_name

    first, third = load_eval_set("v2_front_back"), load_eval_set("v2c_front_back")
    assert third.role == "test" and third.env == first.env and third.episodes == first.episodes
    fields = ("chunk_size", "burn_in_steps", "chunk_policy_seeds", "confidence_threshold")
    assert [getattr(third, f) for f in fields] == [getattr(first, f) for f in fields]
    others = load_suite(suite="suite-v2") + load_suite(suite="suite-v2-val") + load_suite(suite="suite-v2b")
    assert third.seed not in [s.seed for s in others + load_suite()]
    assert world_name("v2c_front_back") == "front_back" and is_test_set("v2c_front_back")
    assert [s.name for s in load_suite(suite="suite-v2c")] == ["v2c_front_back"]


def test_eval_set_rejects_a_bad_role_naming_the_field():
    with pytest.raises(ValueError, match="EvalSet.role must be one of"):
        EvalSet(role="train")
    with pytest.raises(ValueError, match="EvalSet.chunk_policy_seeds"):
        EvalSet(chunk_policy_seeds="yes")


def _eval(spec, cache=None, episodes=12, chunk=4, seed=7):
    return evaluate(
        spec,
        TINY,
        episodes,
        seed,
        chunk_size=chunk,
        burn_in_steps=5,
        record_episode=True,
        chunk_policy_seeds=True,
        chunk_cache=cache,
    )


def test_chunks_with_their_own_policy_seeds_do_not_depend_on_the_chunks_before_them():
    whole = _eval("random", episodes=12)
    last = chunk_seeds(7, 12, 4)[2]
    # the third chunk alone (same env seed, policy seeded with it) repeats the whole run's last 4 episodes
    from bearingrl.evaluation.evaluator import _run_chunk

    prepared = prepare_policy("random", TINY)
    records, _ = _run_chunk(prepared, prepared.make_module(last[0]), 4, last[0], False, None)
    np.testing.assert_array_equal(records.tracking_error_m, whole.records.tracking_error_m[8:])


def test_a_resumed_evaluation_runs_only_the_missing_chunks_and_gives_the_same_numbers(tmp_path, monkeypatch):
    cache = tmp_path / "chunks"
    first = _eval("greedy:K=1", cache)
    files = sorted((cache / "greedy_K_1").glob("chunk*.npz"))
    assert len(files) == 3
    files[1].unlink()  # a kill after the first chunk and before the third was only half-way
    calls = []
    real = evaluate_module._run_chunk
    monkeypatch.setattr(evaluate_module, "_run_chunk", lambda *a, **k: calls.append(a[3]) or real(*a, **k))
    resumed = _eval("greedy:K=1", cache)
    assert calls == [chunk_seeds(7, 12, 4)[1][0]]  # only the missing chunk ran
    for name, values in first.per_episode.items():
        np.testing.assert_array_equal(values, resumed.per_episode[name])
    assert resumed.episode is not None and len(resumed.episode["frames"]) == 26  # the figure episode came back


def test_a_changed_policy_or_world_does_not_reuse_chunks(tmp_path, monkeypatch):
    cache = tmp_path / "chunks"
    _eval("greedy:K=1", cache)
    calls = []
    real = evaluate_module._run_chunk
    monkeypatch.setattr(evaluate_module, "_run_chunk", lambda *a, **k: calls.append(1) or real(*a, **k))
    _eval("greedy:K=1:seed=1", cache)  # another policy seed: other decisions
    assert len(calls) == 3
    evaluate("greedy:K=1", dataclasses.replace(TINY, sigma_deg=9.0), 12, 7, chunk_size=4, burn_in_steps=5,
             chunk_policy_seeds=True, chunk_cache=cache)  # fmt: skip
    assert len(calls) == 6


def test_a_corrupt_chunk_file_is_recomputed(tmp_path):
    cache = tmp_path / "chunks"
    first = _eval("random", cache)
    victim = sorted((cache / "random").glob("chunk*.npz"))[0]
    victim.write_bytes(b"not a zip file")
    again = _eval("random", cache)
    np.testing.assert_array_equal(first.per_episode["return_eq10"], again.per_episode["return_eq10"])


@pytest.mark.parametrize("damage", ["empty", "truncated", "huge_header"])
def test_a_damaged_chunk_file_is_recomputed_without_trusting_its_header(tmp_path, damage):
    import zipfile

    cache = tmp_path / "chunks"
    first = _eval("random", cache)
    victim = sorted((cache / "random").glob("chunk*.npz"))[1]
    whole = victim.read_bytes()
    if damage == "empty":
        victim.write_bytes(b"")
    elif damage == "truncated":
        victim.write_bytes(whole[: len(whole) // 2])
    else:  # a header claiming an array of 2**42 float64 (32 TiB) in a member of a few bytes
        header = io.BytesIO()
        np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (2**42,)})
        with zipfile.ZipFile(victim, "w") as archive:
            for name in ("tracking_error_m", "reward"):
                archive.writestr(f"{name}.npy", np.lib.format.magic(1, 0) + header.getvalue() + b"\0" * 16)
    from bearingrl.evaluation.chunks import npz_is_whole

    assert not npz_is_whole(victim)
    again = _eval("random", cache)
    np.testing.assert_array_equal(first.per_episode["return_eq10"], again.per_episode["return_eq10"])
    assert npz_is_whole(victim) and victim.read_bytes() == whole  # recomputed, and the same bytes


def test_the_cache_needs_independent_chunks():
    with pytest.raises(ValueError, match="chunk_policy_seeds=True"):
        evaluate("random", TINY, 4, 0, chunk_size=2, chunk_cache="somewhere")


def test_a_killed_comparison_resumes_to_the_same_tables(tmp_path, monkeypatch):
    eval_set = dataclasses.replace(
        load_eval_set("v2val_default", {"n_particles": 200, "bins": 20, "obs_bins": 10, "horizon": 25}),
        episodes=9,
        chunk_size=3,
    )
    specs = ["random", "greedy:K=1"]
    whole = tmp_path / "whole"
    run_comparison(specs, eval_set, whole, latency_batches=(), figures=False, progress=False, log=lambda m: None)
    killed = tmp_path / "killed"
    real = evaluate_module._run_chunk
    count = {"n": 0}

    def dies_at_the_fifth_chunk(*args, **kwargs):
        count["n"] += 1
        if count["n"] == 5:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(evaluate_module, "_run_chunk", dies_at_the_fifth_chunk)
    with pytest.raises(KeyboardInterrupt):
        run_comparison(specs, eval_set, killed, latency_batches=(), figures=False, progress=False, log=lambda m: None)
    monkeypatch.setattr(evaluate_module, "_run_chunk", real)
    run_comparison(specs, eval_set, killed, latency_batches=(), figures=False, progress=False, log=lambda m: None)
    for name in ("table.csv", "paired.csv", "episodes.csv"):
        assert (killed / name).read_text() == (whole / name).read_text(), name
    rows = list(csv.DictReader(open(killed / "paired.csv", newline="")))
    assert {r["metric"] for r in rows} >= {"d_mean_error", "d_median_error", "d_lost_track"}


# ----------------------------------------------------------------------------- the fused shield


def test_the_fused_collision_mass_is_the_torch_one_to_float_rounding():
    from bearingrl.envs.shield import SafetyShield, predicted_collision_mass

    cfg = dataclasses.replace(TINY, n_particles=500)
    eager = dataclasses.replace(cfg, backend="eager")
    env = RadiolocationEnv(cfg, batch_size=[16], seed=3, emit_state=True)
    td = env.reset()
    shield = SafetyShield(cfg)
    velocities = (shield.unit_directions * cfg.seeker_speed_mps).expand(16, -1, -1)
    gen = torch.Generator().manual_seed(0)
    checked = 0
    for _ in range(12):
        state = td["state"]
        fused = predicted_collision_mass(state["particles"], state["weights"], state["seeker"], velocities, cfg)
        reference = predicted_collision_mass(state["particles"], state["weights"], state["seeker"], velocities, eager)
        torch.testing.assert_close(fused, reference, atol=2e-6, rtol=0)
        checked += int((reference > 0).sum())
        td["action"] = torch.randint(0, 25, (16,), generator=gen)
        td = env.step(td)["next"]
    # the seeker starts at the centre and flies at random: some candidates must have had mass
    # (particles spread over the domain: the prior alone gives a disc of radius 15 m about 1.8 %)
    assert checked > 0


# ----------------------------------------------------------------------------- planners


def test_greedy_follows_the_worlds_backend_unless_told():
    assert GreedyPolicy(TINY).backend == "fused" and GreedyPolicy(TINY).fused_rng == "counter"
    assert GreedyPolicy(dataclasses.replace(TINY, backend="eager")).backend == "eager"
    told = GreedyPolicy(TINY, backend="fused")
    assert told.fused_rng == "torch"  # an explicit fused backend keeps the eager planner's draws
    assert GreedyPolicy(TINY, backend="eager").backend == "eager"


def test_the_orbit_reference_reads_the_true_target_and_circles_it_outside_d():
    cfg = dataclasses.replace(
        EnvConfig(n_particles=200, bins=20, obs_bins=10, horizon=60),
        target_start=[100.0, 100.0, 0.0, 0.0],
        seeker_start=[60.0, 100.0, 0.0],
    )
    policy = OrbitReference(cfg, radius_m=22.0)
    prepared = prepare_policy("orbit:r=22", cfg)
    assert prepared.privileged and prepared.needs_state
    env = RadiolocationEnv(cfg, batch_size=[2], seed=0, emit_state=True)
    td = env.reset()
    distances = []
    for _ in range(60):
        td = env.step(policy(td))["next"]
        gap = td["state", "target"][:, 0:2] - td["state", "seeker"][:, 0:2]
        distances.append(gap.norm(dim=-1))
    late = torch.stack(distances[20:])  # after the approach
    assert float(late.min()) > cfg.safe_distance_m
    assert float((late - 22.0).abs().max()) < 5.0  # on the circle, within one step of travel
    with pytest.raises(ValueError, match=r"orbit.radius_m must be in \(safe_distance_m=15.0"):
        make_planner("orbit", cfg, radius_m=10.0)


def test_the_orbit_needs_the_state_keys():
    env = RadiolocationEnv(dataclasses.replace(TINY, backend="eager"), batch_size=[1], seed=0)
    with pytest.raises(KeyError, match="emit_state=True"):
        OrbitReference(TINY)(env.reset())


def test_the_zigzag_puts_the_target_in_front_and_behind_by_a_margin():
    cfg = dataclasses.replace(
        EnvConfig(n_particles=200, bins=20, obs_bins=10, horizon=80),
        target_start=[100.0, 100.0, 0.0, 0.0],
        seeker_start=[60.0, 100.0, 0.0],
    )
    policy = make_planner("orbit", cfg, r=22, b=35)
    env = RadiolocationEnv(cfg, batch_size=[1], seed=0, emit_state=True)
    td = env.reset()
    sides, distances = [], []
    for t in range(80):
        td = env.step(policy(td))["next"]
        seeker, target = td["state", "seeker"][0], td["state", "target"][0]
        los = target[0:2] - seeker[0:2]
        heading = torch.stack((torch.cos(seeker[2]), torch.sin(seeker[2])))
        if t >= 20:
            sides.append(float((heading * los).sum() / los.norm()))  # cos of the target's angle off the heading
            distances.append(float(los.norm()))
    sides = np.array(sides)
    assert (sides > 0.2).any() and (sides < -0.2).any()  # in front on the way in, behind on the way out
    assert min(distances) > cfg.safe_distance_m
    with pytest.raises(ValueError, match=r"orbit.offset_deg must be in \[0, 90\)"):
        make_planner("orbit", cfg, b=90)


def test_a_learned_policy_off_its_training_world_is_named_and_its_mix_counts():
    import warnings

    from bearingrl.evaluation.compare import evaluate_on_set
    from bearingrl.evaluation.policy_spec import outside_training

    trained = EnvConfig(randomize={"front_back_prob": [0.3, 0.3], "sigma_deg": [4.0, 11.0]})
    assert outside_training(trained, EnvConfig(sensor="front_back")) == ""  # the mix had the sensor
    assert outside_training(trained, EnvConfig(sigma_deg=10.0)) == ""  # inside the trained range
    assert outside_training(trained, EnvConfig(sigma_deg=20.0)) == "sigma_deg=20.0 (trained on 4-11)"
    assert outside_training(EnvConfig(), EnvConfig(target_speed_mps=2.5)) == "target_speed_mps=2.5 (trained on 1.7)"
    eval_set = dataclasses.replace(
        load_eval_set("v2_front_back", {"n_particles": 200, "bins": 25, "horizon": 25}),
        episodes=2,
        chunk_size=2,
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = evaluate_on_set("pretrained:sac_entropy_shield_avg5", eval_set, latency_batches=())
    assert "sensor=front_back (trained on bearing)" in result.outside_training
    assert any("runs outside the world it was trained on" in str(w.message) for w in caught)


def test_a_suite_s_summary_takes_its_differences_against_the_named_reference(tmp_path):
    """``--reference`` reached each scenario's table but the summary stayed against greedy."""
    import csv

    argv = ["compare", "--eval-set", "suite-v2-val", "--worlds", "noisy", "--episodes", "4", "--chunk-size", "2"]
    argv += ["--set", "horizon=30", "--set", "n_particles=300", "--policies", "greedy:K=1,random"]
    argv += ["--reference", "random", "--latency-batches", ""]
    assert cli.main([*argv, "--no-figures", "--no-progress", "--out", str(tmp_path)]) == 0
    with open(tmp_path / "paired_summary.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert (
        rows
        and {r["reference"] for r in rows} == {"random"}
        and {r["policy"] for r in rows} == {"greedy:K=1", "(minimum detectable)"}
    )
    assert "vs random" in (tmp_path / "summary.md").read_text()


def test_a_test_set_is_known_by_its_role_never_by_its_name(tmp_path):
    from bearingrl.evaluation.eval_set import is_test_set

    looks_like_one = tmp_path / "v2_default.yaml"
    looks_like_one.write_text("name: v2_default\nrole: validation\n")
    assert not is_test_set(looks_like_one)  # named like a test set, a validation set by its role
    plainly_named = tmp_path / "mine.yaml"
    plainly_named.write_text("name: mine\nrole: test\n")
    assert is_test_set(plainly_named)


def test_the_shields_replacements_are_recorded_per_step_and_none_without_a_shield(monkeypatch):
    from bearingrl.envs.shield import SafetyShield

    counted = []
    real = SafetyShield.apply

    def counting(self, tensordict):
        out = real(self, tensordict)
        counted.append(int(self.last_replaced.sum()))
        return out

    monkeypatch.setattr(SafetyShield, "apply", counting)
    shielded = _eval("greedy:K=1+shield:threshold=0.0")
    replaced = shielded.records.shield_replaced
    assert replaced.shape == shielded.records.tracking_error_m.shape and replaced.dtype == bool
    assert int(replaced.sum()) == sum(counted) > 0  # every replacement the shield made, and only those
    np.testing.assert_array_equal(shielded.per_episode["shield_replaced_step_fraction"], replaced.mean(axis=1))
    assert 0 < shielded.summary["shield_replaced_step_fraction"].value < 1
    plain = _eval("greedy:K=1")
    assert not plain.records.shield_replaced.any()
    assert plain.summary["shield_replaced_step_fraction"].value == 0.0


def test_a_chunk_stored_before_the_shield_was_recorded_loads_as_not_recorded(tmp_path):
    cache = tmp_path / "chunks"
    first = _eval("greedy:K=1+shield:threshold=0.0", cache)
    for path in sorted(cache.rglob("chunk*.npz")):  # rewrite each chunk as the older format stored it
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files if k != "shield_replaced"}
        np.savez(path, **arrays)
    again = _eval("greedy:K=1+shield:threshold=0.0", cache)
    assert again.records.shield_replaced is None
    assert np.isnan(again.per_episode["shield_replaced_step_fraction"]).all()
    assert np.isnan(again.summary["shield_replaced_step_fraction"].value)
    np.testing.assert_array_equal(
        first.per_episode["tracking_error_burn_in_m"], again.per_episode["tracking_error_burn_in_m"]
    )
