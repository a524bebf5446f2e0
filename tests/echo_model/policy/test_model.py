"""The ECHO policy model: pi0's block mask, the KV-cached sampler, masking of padded tokens, every Table I variant,
flow matching on a fixed action."""
from dataclasses import replace

import pytest
import torch

from echo_model.encoder.config import EncoderConfig
from echo_model.encoder.model import EventEncoder
from echo_model.policy.model import EchoPolicy, make_attn_mask
from echo_model.policy.config import ACTION_DIM, VARIANTS, ContextConfig, ForesightConfig
from echo_model.recipes import policy_config, recipe_names

SIZE = 32

pytestmark = pytest.mark.usefixtures("one_torch_thread")
SMALL_ENCODER = EncoderConfig(dim=16, grid=4, stem_channels=(4, 8, 8), depth=1, heads=2, mlp_ratio=2.0, norm_groups=2)


def small_config(variant="full", mode="keystep", **changes):
    """The tiny preset shrunk further so a test step takes milliseconds: 32x32 inputs, 4x4 token grids."""
    config = policy_config("tiny", variant, mode, encoder=SMALL_ENCODER)
    sizes = dict(width=32, expert_width=24, depth=2, heads=2, head_dim=8, image_grid=4, language_tokens=8,
                 context=ContextConfig(slots=4), foresight=ForesightConfig(queries=4, target_grid=2))
    return replace(config, **{**sizes, **changes})


def random_batch(config, b=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {
        "rgb": torch.randint(0, 256, (b, SIZE, SIZE, 3), dtype=torch.uint8, generator=g),
        "events": (torch.randint(-2, 3, (b, 6, SIZE, SIZE), generator=g) * 0.5),
        "future_events": (torch.randint(-2, 3, (b, 6, SIZE, SIZE), generator=g) * 0.5),
        "future_valid": torch.tensor([True, False, True][:b]),
        "language": torch.cat([torch.randint(1, 257, (b, 5), generator=g), torch.zeros(b, 3, dtype=torch.long)], 1),
        "state": torch.randn(b, 10, generator=g),
        "context_centres": torch.randn(b, config.context.slots, 3, generator=g),
        "context_mask": torch.tensor([[True, True, False, False]] * b),
        "actions": torch.randn(b, config.horizon, ACTION_DIM, generator=g),
    }


def test_mask_rule_matches_hand_written_matrix():
    # 0 image, 1 event, 2 language, 3 language pad | 4 context, 5 unused slot | 6 foresight | 7 state, 8-9 actions
    real = torch.tensor([[1, 1, 1, 0, 1, 0, 1, 1, 1, 1]], dtype=torch.bool)
    starts = torch.tensor([1, 0, 0, 0, 1, 0, 1, 1, 0, 0], dtype=torch.bool)
    expected = torch.tensor([
        [1, 1, 1, 0, 0, 0, 0, 0, 0, 0],
        [1, 1, 1, 0, 0, 0, 0, 0, 0, 0],
        [1, 1, 1, 0, 0, 0, 0, 0, 0, 0],
        [0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
        [1, 1, 1, 0, 1, 0, 0, 0, 0, 0],
        [0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
        [1, 1, 1, 0, 1, 0, 1, 0, 0, 0],
        [1, 1, 1, 0, 1, 0, 1, 1, 1, 1],
        [1, 1, 1, 0, 1, 0, 1, 1, 1, 1],
        [1, 1, 1, 0, 1, 0, 1, 1, 1, 1],
    ], dtype=torch.bool)
    assert torch.equal(make_attn_mask(real, starts)[0], expected)


def test_model_builds_that_layout():
    """A policy with one image token, one event token, two language slots, two context slots, one foresight query
    and H = 2 gives exactly the hand-written mask; a pad-masked image drops row and column 0."""
    config = replace(policy_config("tiny", "full", "chunk"), width=16, expert_width=16, depth=1, heads=2, head_dim=8,
                     image_grid=1, language_tokens=2, horizon=2, context=ContextConfig(slots=2),
                     foresight=ForesightConfig(queries=1, target_grid=1),
                     encoder=replace(SMALL_ENCODER, grid=1))
    model = EchoPolicy(config)
    batch = {"rgb": torch.zeros(1, 8, 8, 3, dtype=torch.uint8), "events": torch.zeros(1, 6, 8, 8),
             "language": torch.tensor([[7, 0]]), "context_centres": torch.zeros(1, 2, 3),
             "context_mask": torch.tensor([[True, False]])}
    for keep, image_row in ((True, [1, 1, 1, 0, 0, 0, 0, 0, 0, 0]), (False, [0] * 10)):
        _, p_mask, p_starts = model.embed_prefix(batch, torch.tensor([keep]))
        _, s_mask, s_starts = model.embed_suffix(torch.zeros(1, 10), torch.zeros(1, 2, ACTION_DIM), torch.ones(1))
        mask = make_attn_mask(torch.cat([p_mask, s_mask], 1), torch.cat([p_starts, s_starts]))[0].int()
        assert mask.shape == (10, 10)
        assert mask[0].tolist() == image_row
        assert mask[:, 0].tolist() == ([1] * 3 + [0, 1, 0] + [1] * 4 if keep else [0] * 10)
        assert mask[7].tolist() == [int(keep), 1, 1, 0, 1, 0, 1, 1, 1, 1]
        assert mask[4].tolist() == [int(keep), 1, 1, 0, 1, 0, 0, 0, 0, 0]
        assert mask[6].tolist() == [int(keep), 1, 1, 0, 1, 0, 1, 0, 0, 0]
        assert mask[3].sum() == mask[5].sum() == 0


@pytest.mark.parametrize("variant", ["full", "foresight-in-expert"])
def test_cached_sampling_equals_a_full_forward(variant):
    """One Euler step of sample_actions (prefix cached once) equals x - v with v from one joint pass over all tokens."""
    torch.manual_seed(0)
    config = small_config(variant)
    model = EchoPolicy(config).eval()
    batch = random_batch(config)
    noise = torch.randn(3, 1, ACTION_DIM)
    one_step = model.sample_actions(batch, noise=noise, num_steps=1)
    with torch.no_grad():
        prefix, p_mask, p_starts = model.embed_prefix(batch, None)
        suffix, s_mask, s_starts = model.embed_suffix(batch["state"], noise, torch.ones(3))
        mask = make_attn_mask(torch.cat([p_mask, s_mask], 1), torch.cat([p_starts, s_starts]))
        xs = [prefix, suffix]
        for layer in model.layers:
            xs, _ = layer(xs, mask)
        v = model.action_out(model.ln_expert(xs[1])[:, -1:])
    torch.testing.assert_close(one_step, noise - v, rtol=1e-5, atol=1e-5)


def test_padded_tokens_do_not_change_actions():
    torch.manual_seed(1)
    config = small_config("full")
    model = EchoPolicy(config).eval()
    batch = random_batch(config)
    noise = torch.randn(3, 1, ACTION_DIM)
    ref = model.sample_actions(batch, noise=noise)
    changed = dict(batch)
    changed["language"] = batch["language"].clone()
    changed["context_centres"] = batch["context_centres"].clone()
    changed["context_centres"][:, 2:] += 5.0  # unused slots
    assert torch.equal(model.sample_actions(changed, noise=noise), ref)
    changed["context_centres"][:, :2] += 0.5  # used slots matter
    assert not torch.allclose(model.sample_actions(changed, noise=noise), ref)


@pytest.mark.parametrize("variant, keep, key, change", [
    ("rgb+event", "image_keep", "rgb", lambda rgb: 255 - rgb),
    ("full", "event_keep", "events", lambda events: torch.randn_like(events) * 5),  # tokens and context summary
])
def test_pad_masked_inputs_do_not_change_actions(variant, keep, key, change):
    torch.manual_seed(2)
    config = small_config(variant)
    model = EchoPolicy(config).eval()
    batch, noise = random_batch(config), torch.randn(3, 1, ACTION_DIM)
    masked = torch.tensor([False, True, False])
    ref = model.sample_actions(batch, noise=noise, **{keep: masked})
    out = model.sample_actions(dict(batch, **{key: change(batch[key])}), noise=noise, **{keep: masked})
    torch.testing.assert_close(out[[0, 2]], ref[[0, 2]], rtol=0, atol=1e-6)  # masked samples ignore the input
    assert not torch.allclose(out[1], ref[1])  # the kept one does not
    torch.testing.assert_close(model.sample_actions(batch, noise=noise, **{keep: torch.ones(3, dtype=torch.bool)}),
                               model.sample_actions(batch, noise=noise), rtol=0, atol=0)


def test_state_does_not_reach_the_prefix():
    """Segments are block-causal: the prefix (and so the foresight readout) never sees the expert's tokens."""
    torch.manual_seed(2)
    config = small_config("full")
    model = EchoPolicy(config).eval()
    batch = random_batch(config)
    outs = []
    for state in (batch["state"], batch["state"] + 3.0):
        with torch.no_grad():
            prefix, p_mask, p_starts = model.embed_prefix(batch, None)
            suffix, s_mask, s_starts = model.embed_suffix(state, batch["actions"], torch.full((3,), 0.5))
            mask = make_attn_mask(torch.cat([p_mask, s_mask], 1), torch.cat([p_starts, s_starts]))
            xs = [prefix, suffix]
            for layer in model.layers:
                xs, _ = layer(xs, mask)
        outs.append(xs)
    real = p_mask[..., None].expand_as(outs[0][0])  # padded queries attend to nothing; their outputs are unused
    assert torch.equal(outs[0][0][real], outs[1][0][real])
    assert not torch.allclose(outs[0][1], outs[1][1])


@pytest.mark.parametrize("mode", ["keystep", "chunk"])
@pytest.mark.parametrize("variant", list(VARIANTS))
def test_every_variant_trains_and_samples(variant, mode):
    torch.manual_seed(3)
    config = small_config(variant, mode)
    model = EchoPolicy(config)
    v = config.variant
    assert hasattr(model, "encoder") == v.events
    assert hasattr(model, "context") == v.context
    assert (hasattr(model, "context") and model.context.event_proj is not None) == v.event_context
    assert hasattr(model, "foresight_queries") == (v.foresight != "none")
    frozen = {k: t.clone() for k, t in model.foresight_target.state_dict().items()} if v.foresight != "none" else {}
    trainable = [p for p in model.parameters() if p.requires_grad]
    before = [p.detach().clone() for p in trainable]
    optimizer = torch.optim.AdamW(trainable, lr=1e-3)
    batch = random_batch(config)
    for step in range(3):
        loss, terms = model.compute_loss(batch, step)
        assert torch.isfinite(loss)
        assert ("foresight" in terms) == (v.foresight != "none")
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert all(not torch.equal(a, p) for a, p in zip(before, trainable) if p.grad is not None)
    for k, t in frozen.items():
        assert torch.equal(model.foresight_target.state_dict()[k], t)  # the target encoder stays frozen
    actions = model.eval().sample_actions(batch)
    assert actions.shape == (3, config.horizon, ACTION_DIM) and torch.isfinite(actions).all()


def test_presets_build():
    for name in recipe_names("policy"):
        config = policy_config(name, "full")
        assert config.horizon == 1 and config.context.slots == 16 and config.foresight.queries == 16
        assert config.context.max_cells == 64 and config.context.cell_size_m == 0.025
    assert policy_config("tiny", "full", "chunk").horizon == 16
    assert policy_config("tiny", "rgb").rgb_drop == 0.0 and policy_config("tiny", "full").rgb_drop == 0.3
    model = EchoPolicy(policy_config("tiny", "full"))
    batch = random_batch(small_config(), b=2)
    batch.update(rgb=torch.zeros(2, 64, 64, 3, dtype=torch.uint8), events=torch.zeros(2, 6, 64, 64),
                 language=torch.ones(2, 48, dtype=torch.long), context_centres=torch.zeros(2, 16, 3),
                 context_mask=torch.ones(2, 16, dtype=torch.bool))
    assert model.eval().sample_actions(batch).shape == (2, 1, ACTION_DIM)
    with pytest.raises(ValueError, match="unknown variant"):
        policy_config("tiny", "nope")
    with pytest.raises(ValueError, match="horizon"):
        replace(policy_config("tiny"), horizon=4)


def test_pretrained_encoder_seeds_both_copies():
    config = small_config("full")
    model = EchoPolicy(config)
    pretrained = EventEncoder(config.encoder)
    with torch.no_grad():
        for p in pretrained.parameters():
            p.add_(1.0)
    model.load_encoder(pretrained.state_dict())
    for k, t in pretrained.state_dict().items():
        assert torch.equal(model.encoder.state_dict()[k], t) and torch.equal(model.foresight_target.state_dict()[k], t)


def test_flow_matching_recovers_a_fixed_action():
    """Trained on one action, the sampler's 10 Euler steps carry noise to it (the optimal field v = (x - a) / tau
    makes Euler exact, so the remaining error is the network's fit)."""
    torch.manual_seed(4)
    config = small_config("rgb", rgb_drop=0.0, expert_width=64)
    model = EchoPolicy(config)
    target = torch.tensor([0.3, -0.2, 0.1, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0])
    batch = random_batch(config, b=64)
    batch["actions"] = target.expand(64, 1, ACTION_DIM).clone()
    steps = 600
    optimizer = torch.optim.AdamW(model.parameters(), lr=2e-3, weight_decay=0.0)
    schedule = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: 1 - s / steps)
    for _ in range(steps):
        loss, _ = model.compute_loss(batch, step=10**6)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        schedule.step()
    noise = torch.randn(64, 1, ACTION_DIM)
    error = (model.eval().sample_actions(batch, noise=noise) - target).abs()
    assert (noise - target).abs().mean() > 0.7  # where the samples started
    assert error.mean() < 0.05
    assert (error.amax(dim=(1, 2)) < 0.15).float().mean() >= 0.9  # nine samples in ten within 0.15 in every dim


def test_event_drop_pad_masks_the_events_and_the_context_summary():
    torch.manual_seed(0)
    model = EchoPolicy(small_config("full", event_drop=0.4))
    batch = random_batch(model.config, b=2)
    other = {**batch, "events": -batch["events"]}
    slots = model.config.context.slots
    n_image, n_events = model.config.image_grid ** 2, model.config.encoder.grid ** 2
    with torch.no_grad():
        for keep, events_seen in ((True, True), (False, False)):
            event_keep = torch.tensor([keep, True])
            prefix, mask, _ = model.embed_prefix(batch, None, event_keep)
            flipped, _, _ = model.embed_prefix(other, None, event_keep)
            context = slice(prefix.shape[1] - model.config.foresight.queries - slots,
                            prefix.shape[1] - model.config.foresight.queries)
            expected = model.embed_prefix(batch, None)[1].clone()
            expected[0, n_image:n_image + n_events] = keep
            assert torch.equal(mask, expected)
            assert (not torch.allclose(prefix[0, context], flipped[0, context])) is events_seen
            assert not torch.allclose(prefix[1, context], flipped[1, context])  # the other sample keeps its events


def test_one_draw_drops_the_rgb_or_the_events_never_both():
    torch.manual_seed(1)
    model = EchoPolicy(small_config("full", rgb_drop=0.3, event_drop=0.5))
    batch = random_batch(model.config, b=4000)
    batch["future_valid"] = torch.ones(4000, dtype=torch.bool)
    seen = {}

    def capture(batch, image_keep, event_keep=None):
        seen.update(image=image_keep, events=event_keep)
        raise StopIteration

    model.embed_prefix = capture
    with pytest.raises(StopIteration):
        model.compute_loss(batch)
    image, events = seen["image"].float(), seen["events"].float()
    assert ((1 - image) * (1 - events)).sum() == 0
    assert abs(1 - image.mean().item() - 0.3) < 0.03 and abs(1 - events.mean().item() - 0.5) < 0.03
    with pytest.raises(ValueError, match="every sample keeps its RGB or its events"):
        small_config("full", rgb_drop=0.3, event_drop=0.7)
    with pytest.raises(ValueError, match="no event tokens to drop"):
        policy_config("tiny", "rgb", event_drop=0.2)


def test_state_noise_moves_the_pose_entries_in_training_only():
    torch.manual_seed(2)
    model = EchoPolicy(small_config("rgb", state_noise_m=0.01, state_noise_rot=0.1))
    batch = random_batch(model.config, b=4000)
    seen = []

    def capture(state, x_tau, tau):
        seen.append(state)
        raise StopIteration

    model.embed_suffix = capture
    for training in (True, False):
        model.train(training)
        with pytest.raises(StopIteration):
            model.compute_loss(batch)
    noise = seen[0] - batch["state"]
    assert abs(noise[:, :3].std().item() - 0.01) < 0.0005 and abs(noise[:, 3:9].std().item() - 0.1) < 0.005
    assert abs(noise[:, :9].mean().item()) < 0.002 and torch.equal(noise[:, 9], torch.zeros(4000))  # fingers exact
    assert torch.equal(seen[1], batch["state"])  # no noise outside training
    with pytest.raises(ValueError, match="--state-noise-m"):
        small_config("rgb", state_noise_m=-0.01)
