"""`--wandb online` where it cannot work fails fast: it logs offline and says so."""

from __future__ import annotations


def test_wandb_online_without_a_key_falls_back_to_offline_at_once(tmp_path, monkeypatch, capsys):
    # No network is touched: without a key the check stops before any connection.
    from bearingrl.training import loggers

    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.netrc
    assert loggers.wandb_online_problem() == "no API key (set WANDB_API_KEY or run `wandb login`)"
    seen = {}

    class FakeWandb:
        def __init__(self, **kwargs):
            seen.update(kwargs)

    monkeypatch.setattr("torchrl.record.loggers.WandbLogger", FakeWandb)
    monkeypatch.setattr(loggers.RunLogger, "_define_panels", lambda self: None)
    loggers.RunLogger(tmp_path, "run", {}, csv=False, wandb_mode="online")
    assert seen["offline"] is True
    assert "warning: wandb online: no API key" in capsys.readouterr().err
