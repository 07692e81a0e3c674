"""The training objective (dalewm.model.objective): the SPEC table, overrides, the checks, its label."""

import pytest

from dalewm.model.objective import SWEEPABLE, VARIANT_NAMES, VARIANTS, WEIGHT_FIELDS, Objective


def test_the_variants_defaults_are_the_spec_table():
    assert [o.weights for o in VARIANTS.values()] == [
        {"lambda_sig": 0.09, "alpha": 0.0, "beta": 0.0, "reward": 0.0, "value": 0.0},
        {"lambda_sig": 0.0, "alpha": 0.0, "beta": 0.0, "reward": 0.0, "value": 0.0},
        {"lambda_sig": 0.09, "alpha": 0.1, "beta": 0.0, "reward": 0.0, "value": 0.0},
        {"lambda_sig": 0.09, "alpha": 0.1, "beta": 0.1, "reward": 0.05, "value": 0.01},
        {"lambda_sig": 0.09, "alpha": 0.1, "beta": 0.1, "reward": 0.0, "value": 0.0},
    ]
    assert tuple(VARIANTS) == VARIANT_NAMES == ("lewm", "no_sigreg", "inverse_only", "all_heads", "dalewm")
    assert {o.variant: o.active_heads() for o in VARIANTS.values()} == {
        "lewm": (), "no_sigreg": (), "inverse_only": ("inverse",), "all_heads": ("inverse", "goal", "reward", "value"),
        "dalewm": ("inverse", "goal")}
    assert set(SWEEPABLE) < set(WEIGHT_FIELDS) == set(Objective.model_fields) - {"variant"}


def test_overrides_label_and_order():
    beta = Objective.of("dalewm", beta=0.3, alpha=None)
    assert beta.beta == 0.3 and beta.alpha == 0.1 and beta.head("goal") == 0.3
    assert beta.overrides == {"beta": 0.3} and beta.label == "dalewm(beta=0.3)"
    assert VARIANTS["dalewm"].label == "dalewm" and VARIANTS["dalewm"].overrides == {}
    assert Objective.of("inverse_only", alpha=0.5, lambda_sig=0.2).label == "inverse_only(lambda_sig=0.2,alpha=0.5)"
    arms = [Objective.of("dalewm", beta=0.3), VARIANTS["lewm"], Objective.of("dalewm", beta=0.03), VARIANTS["all_heads"]]
    assert [a.label for a in sorted(arms, key=Objective.sort_key)] == [
        "lewm", "all_heads", "dalewm(beta=0.03)", "dalewm(beta=0.3)"]


def test_a_dump_is_complete_and_reads_back_equal():
    """What a job id hashes and a record stores: every weight, named, and the same object back."""
    o = Objective.of("all_heads", beta=0.03)
    assert list(o.to_dict()) == ["variant", *WEIGHT_FIELDS]
    assert Objective(**o.to_dict()) == o and hash(Objective(**o.to_dict())) == hash(o)


@pytest.mark.parametrize("kwargs, field, reason", [
    ({"variant": "lewm", "alpha": 0.1}, "alpha", "variant lewm has no inverse head"),
    ({"variant": "inverse_only", "beta": 0.1}, "beta", "variant inverse_only has no goal-action head"),
    ({"variant": "dalewm", "reward": 0.1}, "reward", "variant dalewm has no reward head"),
    ({"variant": "no_sigreg", "lambda_sig": 0.09}, "lambda_sig", "variant no_sigreg has no SIGReg term"),
    ({"variant": "dalewm", "beta": -0.1}, "beta", "must be a finite number >= 0"),
    ({"variant": "dalewm", "alpha": float("nan")}, "alpha", "must be a finite number >= 0"),
    ({"variant": "lewm2"}, "variant", "unknown variant 'lewm2'"),
    ({"variant": "lewm", "gamma": 1.0}, "gamma", "not a loss weight"),
])
def test_an_objective_the_variant_cannot_train_names_its_field(kwargs, field, reason):
    with pytest.raises(ValueError, match=f"{field}: {reason}"):
        Objective.of(**kwargs)
