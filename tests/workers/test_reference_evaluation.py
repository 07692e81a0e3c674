"""References through Ray: the evaluation's episodes and result layout, worker-count independence, and
the oracle reference being the oracle model's evaluation."""

from __future__ import annotations

import numpy as np
import pytest

from dalewm.data.dataset import split_episodes
from dalewm.envs import make
from dalewm.errors import InputError
from dalewm.planning.cem import CEMConfig
from dalewm.planning.mpc import evaluation_episodes
from dalewm.planning.references import make_controller, run_controller_episodes

SEEDS, EPISODES = (0, 1), 3
CFG = CEMConfig(samples=24, iterations=2, elites=4)


def test_controllers_give_the_in_process_numbers_on_any_worker_count(ray_session, tiny_tworoom):
    from workers.evaluation import evaluate_reference

    split = split_episodes(tiny_tworoom.num_episodes, seed=0)
    task = make("tworoom", resolution=tiny_tworoom.resolution)
    for name in ("greedy", "random"):
        one = evaluate_reference(name, tiny_tworoom.path, SEEDS, EPISODES, workers=1)
        two = evaluate_reference(name, tiny_tworoom.path, SEEDS, EPISODES, workers=2)
        assert one.stage == "evaluate" and one.attrs["reference"] == name and one.attrs["solver"] is None
        assert one.attrs["model"] == {"kind": "reference", "name": name}
        for array in ("success", "steps_to_success", "final_cost", "pairs"):
            assert np.array_equal(one.arrays[array][1], two.arrays[array][1]), (name, array)
        for i, seed in enumerate(SEEDS):
            local = run_controller_episodes(task, evaluation_episodes(tiny_tworoom, split, seed, EPISODES),
                                            make_controller(name))
            assert one.arrays["success"][1][i].tolist() == [r.success for r in local]
            assert one.arrays["final_cost"][1][i].tolist() == [r.final_cost for r in local]
        success = one.arrays["success"][1]
        assert one.metrics["online_success"].value == pytest.approx(100.0 * success.mean())
        assert one.metrics["online_success"].n == success.size


def test_the_oracle_reference_is_the_oracle_models_evaluation(ray_session, tiny_tworoom):
    from workers.evaluation import evaluate, evaluate_reference

    ref = evaluate_reference("oracle", tiny_tworoom.path, (0,), 2, workers=1, solver=CFG)
    direct = evaluate({"kind": "oracle", "task": "tworoom", "dataset": str(tiny_tworoom.path)}, tiny_tworoom.path,
                      (0,), 2, 1, CFG)
    assert ref.attrs["reference"] == "oracle" and ref.attrs["solver"] == CFG.to_dict()
    for array in ("success", "final_cost", "pairs"):
        assert np.array_equal(ref.arrays[array][1], direct.arrays[array][1])
    greedy = evaluate_reference("greedy", tiny_tworoom.path, (0,), 2, workers=1)
    assert np.array_equal(greedy.arrays["pairs"][1], ref.arrays["pairs"][1])  # the same episodes


def test_bad_references_are_input_errors(ray_session, tiny_tworoom):
    from workers.evaluation import evaluate_reference

    with pytest.raises(InputError, match="unknown reference"):
        evaluate_reference("expert", tiny_tworoom.path, (0,), 1)
    with pytest.raises(InputError, match="held-out"):
        evaluate_reference("greedy", tiny_tworoom.path, (0,), 50)
