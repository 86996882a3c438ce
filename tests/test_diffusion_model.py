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
from gromp_policies.diffusion.encoder import ObservationEncoder, ShearEncoder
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


def test_observation_encoder_concatenates_proprio():
    enc = ObservationEncoder(EncoderConfig(channels=(4, 8), feature_dim=16))
    proprio = torch.randn(3, 9)
    out = enc(torch.randn(3, 4, 13, 18), proprio)
    assert out.shape == (3, 25) and enc.output_dim == 25
    torch.testing.assert_close(out[:, 16:], proprio)
    with pytest.raises(ValueError, match="batch sizes"):
        enc(torch.randn(2, 4, 13, 18), proprio)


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
    assert dataclasses.replace(cfg.data).pairs_per_episode == 64


def test_importing_packages_does_not_import_torch():
    code = (
        "import sys, gromp_policies, gromp_policies.lie, gromp_envs; "
        "assert 'torch' not in sys.modules, 'torch was imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
