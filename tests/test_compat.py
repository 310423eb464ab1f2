"""The torchrl internals bearingrl reads (``bearingrl._compat``): each accessor still finds what
it needs. If torchrl renames or changes one of them, these tests fail first, naming it."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict, TensorDictBase

from bearingrl import EnvConfig, RadiolocationEnv
from bearingrl._compat import collector_carrier, load_replay_writer_state, replay_writer_state


def test_the_collector_carrier_is_the_next_step_data_the_policy_reads():
    from torchrl.collectors import Collector

    env = RadiolocationEnv(EnvConfig(n_particles=50, bins=10, obs_bins=5, horizon=4), batch_size=[3], seed=0)
    collector = Collector(env, None, frames_per_batch=6, total_frames=12)  # None: random actions
    try:
        carrier = collector_carrier(collector)
        assert isinstance(carrier, TensorDictBase) and carrier.batch_size == torch.Size([3])
        batch = next(iter(collector))  # two steps of three envs
        carrier = collector_carrier(collector)
        # the carrier holds the observation after the batch's last step: where the next batch starts
        assert torch.equal(carrier["belief"], batch["next", "belief"][:, -1])
        carrier.set("seeker", torch.zeros(3, 4))  # the collector's own data, not a copy
        assert torch.equal(collector_carrier(collector)["seeker"], torch.zeros(3, 4))
    finally:
        collector.shutdown()
    with pytest.raises(RuntimeError, match=r"no next-step TensorDict '_carrier'"):
        collector_carrier(object())  # what a changed torchrl would give: a loud, named error


def test_the_replay_writer_state_round_trips_the_cursor():
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    def buffer():
        return TensorDictReplayBuffer(storage=LazyTensorStorage(4), batch_size=2)

    full = buffer()
    full.extend(TensorDict({"x": torch.arange(6.0)}, batch_size=[6]))  # wraps around: cursor at 2
    state = replay_writer_state(full)
    assert isinstance(state, dict) and state  # torchrl 0.15: {"_cursor": 2, "_write_count": 6}
    fresh = buffer()
    fresh.extend(TensorDict({"x": torch.arange(4.0)}, batch_size=[4]))
    load_replay_writer_state(fresh, state)
    fresh.extend(TensorDict({"x": torch.tensor([9.0])}, batch_size=[1]))
    full.extend(TensorDict({"x": torch.tensor([9.0])}, batch_size=[1]))
    assert torch.equal(fresh.storage.get(torch.arange(4))["x"], torch.tensor([0.0, 1.0, 9.0, 3.0]))
    assert torch.equal(full.storage.get(torch.arange(4))["x"], torch.tensor([4.0, 5.0, 9.0, 3.0]))
