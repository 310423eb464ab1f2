"""The model zoo: every shipped policy has a card, and the cards say what the files hold."""

from __future__ import annotations

import torch

from bearingrl.cli import main
from bearingrl.evaluation.zoo import model_cards
from bearingrl.training.config import shipped_config_names
from bearingrl.training.policy_io import pretrained_names, pretrained_path


def test_every_shipped_policy_has_a_card_read_from_its_file():
    cards = {c.name: c for c in model_cards()}
    assert sorted(cards) == pretrained_names()
    for name, card in cards.items():
        data = torch.load(pretrained_path(name), map_location="cpu", weights_only=True)
        assert card.algorithm == data["config"]["algorithm"].upper()
        assert card.frames == data["frames"]
        assert card.use_for and card.trains_it and card.config
        assert card.config in shipped_config_names(), f"{name} comes from no shipped config: {card.config!r}"
    learner = cards["sac_entropy_shield_avg5"]
    assert learner.shield and learner.trained_on == "bearing sensor" and learner.algorithm == "SAC"
    assert set(learner.scores) == {"default", "noisy", "fast", "front_back"}  # its test-set run
    assert learner.scores["default"].endswith("(better)")


def test_a_card_says_a_mixed_training_world_in_words():
    from bearingrl.evaluation.zoo import _trained_on

    mixed = _trained_on({"randomize": {"front_back_prob": [0.3, 0.3], "sigma_deg": [4.0, 11.0]}})
    assert mixed == "bearing sensor, the front/back sensor in a share 0.3 of episodes, bearing noise 4-11 deg"
    assert _trained_on({"sensor": "front_back", "target_speed_mps": 2.5}) == "front_back sensor, target 2.5 m/s"
    assert _trained_on({"n_emitters": 2}) == "bearing sensor, 2 emitters"


def test_zoo_lists_every_policy_and_shows_one_card(capsys):
    assert main(["zoo"]) == 0
    out = capsys.readouterr().out
    assert all(f"`pretrained:{name}`" in out for name in pretrained_names())
    assert main(["zoo", "pretrained:sac_entropy_shield_avg5"]) == 0
    assert "trains it:" in capsys.readouterr().out
    assert main(["zoo", "nothing"]) == 2
    assert "no shipped policy 'nothing'" in capsys.readouterr().err


def test_the_recorded_policy_facts_are_current_and_a_stale_entry_is_read_from_the_file(tmp_path, monkeypatch):
    import json

    from bearingrl.evaluation import zoo

    recorded = json.loads(zoo.META_FILE.read_text())
    assert recorded == zoo.policy_meta(refresh=True), "run `bearingrl zoo --refresh` after changing a policy file"
    stale = {name: {**entry, "frames": -1} for name, entry in recorded.items()}
    stale["sac_entropy_shield_avg5"]["sha256"] = "0" * 64  # as if the file had been replaced
    fake = tmp_path / "policy_meta.json"
    fake.write_text(json.dumps(stale))
    monkeypatch.setattr(zoo, "META_FILE", fake)
    meta = zoo.policy_meta()
    assert meta["sac_entropy_shield_avg5"]["frames"] == recorded["sac_entropy_shield_avg5"]["frames"]  # from the file
    assert meta["dqn_entropy_shield_front_back_avg5"]["frames"] == -1  # a matching hash is trusted (no torch)


def test_zoo_prints_its_table_without_importing_torch():
    import subprocess
    import sys

    code = "import sys; from bearingrl.cli import main; main(['zoo']); assert 'torch' not in sys.modules, 'torch'"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-1000:]
    assert "sac_entropy_shield_avg5" in done.stdout
