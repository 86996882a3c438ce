"""Noise-prediction U-Net, shear encoder and configs of the Diffusion Policy baseline."""

import dataclasses
import json
import subprocess
import sys

import pytest
import torch

from gromp_policies.diffusion.config import (
    DiffusionConfig,
    EncoderConfig,
    NoiseConfig,
    PolicyConfig,
    UnetConfig,
    get_profile,
)
from gromp_policies.diffusion.encoder import ObservationEncoder, ShearEncoder, SpatialSoftmax
from gromp_policies.diffusion.model import (
    ConditionalResidualBlock1D,
    ConditionalUnet1D,
    SinusoidalPosEmb,
)

torch.set_num_threads(1)


@pytest.mark.parametrize(
    "down_dims,horizon", [((16,), 8), ((16, 32), 8), ((16, 32, 64), 8), ((8, 16, 32), 16)]
)
@pytest.mark.parametrize("batch", [1, 3])
def test_unet_output_shape(down_dims, horizon, batch):
    torch.manual_seed(0)
    net = ConditionalUnet1D(
        9, 20, UnetConfig(down_dims=down_dims, n_groups=4, diffusion_step_embed_dim=8)
    )
    x = torch.randn(batch, horizon, 9)
    out = net(x, torch.arange(batch), torch.randn(batch, 20))
    assert out.shape == (batch, horizon, 9)
    assert torch.isfinite(out).all()


def test_unet_scalar_timestep_matches_vector():
    torch.manual_seed(0)
    net = ConditionalUnet1D(
        9, 5, UnetConfig(down_dims=(8, 16), n_groups=4, diffusion_step_embed_dim=8)
    )
    x, c = torch.randn(2, 8, 9), torch.randn(2, 5)
    torch.testing.assert_close(net(x, 7, c), net(x, torch.tensor([7, 7]), c))


def test_unet_depends_on_condition_and_step():
    torch.manual_seed(0)
    net = ConditionalUnet1D(
        9, 5, UnetConfig(down_dims=(8, 16), n_groups=4, diffusion_step_embed_dim=8)
    )
    x, c = torch.randn(1, 8, 9), torch.randn(1, 5)
    base = net(x, 3, c)
    assert not torch.allclose(base, net(x, 3, c + 1.0))
    assert not torch.allclose(base, net(x, 40, c))


def test_unet_rejects_bad_shapes():
    net = ConditionalUnet1D(
        9, 5, UnetConfig(down_dims=(8, 16, 32), n_groups=4, diffusion_step_embed_dim=8)
    )
    with pytest.raises(ValueError, match="divisible"):
        net(torch.randn(1, 6, 9), 0, torch.randn(1, 5))
    with pytest.raises(ValueError, match="sample"):
        net(torch.randn(1, 8, 7), 0, torch.randn(1, 5))
    with pytest.raises(ValueError, match="global_cond"):
        net(torch.randn(2, 8, 9), 0, torch.randn(1, 5))
    with pytest.raises(ValueError, match="timestep"):
        net(torch.randn(2, 8, 9), torch.tensor([1, 2, 3]), torch.randn(2, 5))


def test_sinusoidal_embedding():
    emb = SinusoidalPosEmb(8)
    out = emb(torch.tensor([0, 1, 50]))
    assert out.shape == (3, 8)
    # step 0: sin terms 0, cos terms 1
    torch.testing.assert_close(out[0], torch.tensor([0.0] * 4 + [1.0] * 4))
    assert not torch.allclose(out[1], out[2])
    with pytest.raises(ValueError):
        SinusoidalPosEmb(7)


def test_film_block_scale_and_bias_come_from_condition():
    torch.manual_seed(0)
    block = ConditionalResidualBlock1D(4, 8, cond_dim=3, kernel_size=3, n_groups=4)
    x = torch.randn(2, 4, 8)
    assert block(x, torch.zeros(2, 3)).shape == (2, 8, 8)
    # FiLM layer maps the condition to 2 * out_channels (scale and bias per channel)
    assert block.cond_encoder[-1].out_features == 16
    assert not torch.allclose(block(x, torch.zeros(2, 3)), block(x, torch.ones(2, 3)))


@pytest.mark.parametrize("padding,flat", [("same", 64 * 3 * 4), ("valid", 64 * 1 * 2)])
def test_shear_encoder_paper_layers(padding, flat):
    enc = ShearEncoder(EncoderConfig(padding=padding))
    assert enc.flat_dim == flat
    convs = [m for m in enc.conv if isinstance(m, torch.nn.Conv2d)]
    assert [(c.in_channels, c.out_channels, c.kernel_size) for c in convs] == [
        (4, 16, (4, 4)),
        (16, 64, (4, 4)),
    ]
    out = enc(torch.randn(5, 4, 13, 18))
    assert out.shape == (5, 128)


def test_shear_encoder_errors():
    with pytest.raises(ValueError, match="too small"):
        ShearEncoder(EncoderConfig(padding="valid", shear_shape=(4, 6, 6)))
    enc = ShearEncoder(EncoderConfig())
    with pytest.raises(ValueError, match="shear must be"):
        enc(torch.randn(1, 4, 18, 13))


@pytest.mark.parametrize("kind", ["coord", "keypoints"])
def test_location_keeping_encoders_shapes(kind):
    enc = ShearEncoder(EncoderConfig(kind=kind, channels=(8, 16), feature_dim=32))
    out = enc(torch.randn(5, 4, 13, 18))
    assert out.shape == (5, 32)
    convs = [m for m in enc.conv if isinstance(m, torch.nn.Conv2d)]
    assert convs[0].in_channels == (6 if kind == "coord" else 4)
    if kind == "keypoints":
        assert not any(isinstance(m, torch.nn.MaxPool2d) for m in enc.conv)
        assert enc.flat_dim == 3 * 16 + 4


def test_spatial_softmax_finds_the_peak():
    ss = SpatialSoftmax(13, 18)
    x = torch.full((2, 3, 13, 18), -1e4)
    peaks = [(0, 0), (12, 17), (6, 9)]  # (row, column)
    for k, (r, c) in enumerate(peaks):
        x[:, k, r, c] = 0.0
    uv = ss(x)
    assert uv.shape == (2, 3, 2)
    for k, (r, c) in enumerate(peaks):
        expected = torch.tensor([-1 + 2 * c / 17, -1 + 2 * r / 12])  # (u = column, v = row)
        torch.testing.assert_close(uv[0, k], expected)
    flat = ss(torch.zeros(1, 1, 13, 18))  # uniform map -> centre
    torch.testing.assert_close(flat, torch.zeros(1, 1, 2), atol=1e-6, rtol=0)


def test_coord_channels_break_translation_equivariance():
    """The paper's CNN answers a translated pattern with a translated response (so after
    pooling it barely knows where the contact is); with coordinate channels it does not."""
    torch.manual_seed(0)
    coord = ShearEncoder(EncoderConfig(kind="coord", channels=(4, 8), feature_dim=8))
    cnn = ShearEncoder(EncoderConfig(kind="cnn", channels=(4, 8), feature_dim=8))
    with torch.no_grad():
        cnn.conv[1].weight.copy_(coord.conv[1].weight[:, :4])
        cnn.conv[1].bias.copy_(coord.conv[1].bias)
    a, b = torch.zeros(1, 4, 13, 18), torch.zeros(1, 4, 13, 18)
    a[0, :, 2, 2] = 1.0
    b[0, :, 10, 15] = 1.0  # the same blip moved by (8, 13) cells

    def first_layer(enc, x):
        if enc.config.kind == "coord":
            x = torch.cat([x, enc.coords[None]], dim=1)
        return enc.conv[:3](x)  # pad, conv, relu

    def patches(enc):
        return first_layer(enc, a)[..., 0:4, 0:4], first_layer(enc, b)[..., 8:12, 13:17]

    torch.testing.assert_close(*patches(cnn))
    pa, pb = patches(coord)
    assert (pa - pb).abs().max() > 1e-3


def test_observation_encoder_concatenates_proprio():
    enc = ObservationEncoder(EncoderConfig(channels=(4, 8), feature_dim=16))
    proprio = torch.randn(3, 9)
    out = enc(torch.randn(3, 4, 13, 18), proprio)
    assert out.shape == (3, 25) and enc.output_dim == 25
    torch.testing.assert_close(out[:, 16:], proprio)
    with pytest.raises(ValueError, match="batch sizes"):
        enc(torch.randn(2, 4, 13, 18), proprio)


def test_observation_encoder_time_steps_and_inhand():
    cfg = EncoderConfig(channels=(4, 8), feature_dim=16)
    enc = ObservationEncoder(cfg, 9, n_obs_steps=2, inhand_dim=3)
    assert enc.step_dim == 28 and enc.output_dim == 56
    shear, proprio, inhand = (
        torch.randn(3, 2, 4, 13, 18),
        torch.randn(3, 2, 9),
        torch.randn(3, 2, 3),
    )
    out = enc(shear, proprio, inhand)
    assert out.shape == (3, 56)
    # step t's block is [VF(shear_t), proprio_t, inhand_t], in time order
    for t in range(2):
        block = out[:, 28 * t : 28 * (t + 1)]
        torch.testing.assert_close(block[:, :16], enc.shear_encoder(shear[:, t]))
        torch.testing.assert_close(block[:, 16:25], proprio[:, t])
        torch.testing.assert_close(block[:, 25:], inhand[:, t])
    with pytest.raises(ValueError, match="inhand"):
        enc(shear, proprio)
    with pytest.raises(ValueError, match="proprio must be"):
        enc(shear, proprio[:, :1], inhand)


def test_config_validation():
    with pytest.raises(ValueError, match="divisible"):
        PolicyConfig(horizon=6, unet=UnetConfig(down_dims=(8, 16, 32), n_groups=4))
    with pytest.raises(ValueError, match="n_groups"):
        UnetConfig(down_dims=(12, 16), n_groups=8)
    with pytest.raises(ValueError, match="inference_scale"):
        NoiseConfig(num_train_timesteps=100, inference_scale=7)
    with pytest.raises(ValueError, match="n_action_steps"):
        PolicyConfig(n_action_steps=9)
    with pytest.raises(ValueError, match="unknown profile"):
        get_profile("huge")
    with pytest.raises(ValueError, match="inhand_input"):
        PolicyConfig(inhand_input="truth")
    with pytest.raises(ValueError, match="n_obs_steps"):
        PolicyConfig(n_obs_steps=0)
    with pytest.raises(ValueError, match="kind"):
        EncoderConfig(kind="resnet")
    with pytest.raises(ValueError, match="select"):
        get_profile("quick").with_train(select="best")
    assert NoiseConfig(num_train_timesteps=100, inference_scale=10).num_inference_steps == 10


@pytest.mark.parametrize("name", ["quick", "paper", "tiny"])
def test_config_json_round_trip(name):
    cfg = get_profile(name)
    back = DiffusionConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert back == cfg
    with pytest.raises(ValueError, match="unknown"):
        DiffusionConfig.from_dict({"train": {"nope": 1}})


def test_presets_match_paper_shapes():
    for name in ("quick", "paper"):
        pc = get_profile(name).policy
        assert (pc.horizon, pc.n_action_steps, pc.obs_feature_dim) == (8, 4, 137)
        assert pc.noise.beta_schedule == "squaredcos_cap_v2"
    assert get_profile("paper").policy.unet.down_dims == (256, 512, 1024)
    cfg = DiffusionConfig.preset("quick", seed=5, num_steps=7)
    assert (cfg.train.seed, cfg.train.num_steps) == (5, 7)
    assert (cfg.n_obs_steps, cfg.inhand_input, cfg.encoder) == (1, "none", "cnn")
    obs = DiffusionConfig.preset("quick", n_obs_steps=2, inhand_input="ihp", encoder="keypoints")
    assert (obs.n_obs_steps, obs.inhand_input, obs.encoder) == (2, "ihp", "keypoints")
    assert obs.policy.obs_feature_dim == 2 * (128 + 9 + 3)
    assert obs.policy.unet == cfg.policy.unet  # only the observation side changed
    back = DiffusionConfig.from_dict(json.loads(json.dumps(obs.to_dict())))
    assert back == obs
    assert dataclasses.replace(cfg.data).pairs_per_episode == 64


def test_importing_packages_does_not_import_torch():
    code = (
        "import sys, gromp_policies, gromp_policies.lie, gromp_envs; "
        "assert 'torch' not in sys.modules, 'torch was imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_updated_changes_fields_by_dotted_path():
    from gromp_policies.diffusion.train import parse_assignment

    cfg = get_profile("quick")
    new = cfg.updated({"data.val_ratio": 0.0, "policy.noise.eta": 0.5, "train.select": "final"})
    assert (new.data.val_ratio, new.policy.noise.eta, new.train.select) == (0.0, 0.5, "final")
    assert new.policy.unet == cfg.policy.unet and cfg.data.val_ratio == 0.2
    with pytest.raises(ValueError, match="unknown config field"):
        cfg.updated({"data.nope": 1})
    with pytest.raises(ValueError, match="unknown config section"):
        cfg.updated({"model.eta": 1})
    with pytest.raises(ValueError, match="eta"):
        cfg.updated({"policy.noise.eta": 2.0})  # validated like any config
    assert parse_assignment("data.val_ratio=0") == ("data.val_ratio", 0)
    assert parse_assignment("train.select=final") == ("train.select", "final")
    assert parse_assignment("data.normalize_rotations=true") == ("data.normalize_rotations", True)
    with pytest.raises(ValueError, match="PATH=VALUE"):
        parse_assignment("novalue")
