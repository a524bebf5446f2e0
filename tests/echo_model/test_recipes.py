"""The recipe registry: every recipe builds, unknown names get a "did you mean", the variants likewise."""
from __future__ import annotations

import pytest

from echo_model.policy.config import VARIANTS
from echo_model.recipes import RECIPES, lookup, policy_config, recipe, recipe_names


def test_every_recipe_is_registered_once_under_its_kind():
    assert recipe_names("pretrain") == ["tiny", "paper"] and recipe_names("policy") == ["tiny", "base"]
    assert all(key == f"{r.kind}/{r.name}" for key, r in RECIPES.items())
    assert recipe("pretrain", "paper").model.encoder.dim == 1024 and recipe("pretrain", "tiny").train.batch_size == 8
    assert recipe("policy", "tiny").model.encoder == recipe("pretrain", "tiny").model.encoder


@pytest.mark.parametrize("call, words", [
    (lambda: recipe("pretrain", "papr"), "unknown pretrain recipe 'papr'; did you mean 'paper'?"),
    (lambda: recipe("policy", "tiy"), "did you mean 'tiny'?"),
    (lambda: recipe("policy", "paper"), "unknown policy recipe 'paper' (choose from tiny, base)"),
    (lambda: policy_config("tiny", "no-foresigth"), "did you mean 'no-foresight'?"),
    (lambda: recipe("train", "tiny"), "recipe kind"),
])
def test_unknown_names_suggest_the_closest(call, words):
    with pytest.raises(ValueError) as err:
        call()
    assert words in str(err.value)


def test_lookup_without_a_close_name_lists_the_choices():
    with pytest.raises(ValueError, match=r"unknown variant 'zzz' \(choose from rgb, "):
        lookup(VARIANTS, "zzz", "variant")
