"""The IHP network: a convolutional VAE whose latent also feeds a pose-regression MLP.

Layers follow the paper's table ("IHP layers"); shapes for the default 26 x 36 input
(``B`` batch):

======================  ======================================  ====================
segment                 layer                                   output
======================  ======================================  ====================
encoder                 Conv2d 6->12, 3x3, pad 1, ReLU          (B, 12, 26, 36)
                        MaxPool 2                               (B, 12, 13, 18)
                        Conv2d 12->32, 3x3, pad 1, ReLU         (B, 32, 13, 18)
                        MaxPool 2                               (B, 32, 6, 9)
                        Flatten                                 (B, h = 1728)
                        Linear h->256, ReLU                     (B, 256)
                        2 x Linear 256->256                     mu, log-variance
                        sample ``mu + exp(logvar / 2) * eps``   (B, 256)
predictor               Linear 256->84, ReLU, Linear 84->3      (B, 3) normalised pose
decoder                 Linear 256->256, ReLU                   (B, 256)
                        Linear 256->h, ReLU, reshape            (B, 32, 6, 9)
                        ConvTranspose2d 32->12, 4x4, stride 2,  (B, 12, 13, 18)
                        pad 1, output_padding (1, 0), ReLU
                        ConvTranspose2d 12->6, 4x4, stride 2,   (B, 6, 26, 36)
                        pad 1, output_padding (0, 0)
======================  ======================================  ====================

The paper lists "4x4, MaxPool(2)" for the decoder's transposed convolutions; a max-pool has
no inverse, so we read it as the matching 2x upsampling: kernel 4, stride 2, padding 1 gives
exactly ``2 * n`` outputs for ``n`` inputs, and an ``output_padding`` of ``n_in - 2 * n_pooled``
(0 or 1) per dimension restores the row/column that the floor of each max-pool dropped. The
decoder output therefore has exactly the input size for any input of at least 4 x 4.

The reconstruction head ends in a sigmoid for ``input_mode="raw"`` (inputs in ``[0, 1]``) and
in a tanh for ``input_mode="diff"`` (differences in ``[-1, 1]``).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from gromp_policies.inhand.config import NUM_FINGERS, IHPConfig

#: Image input channels: RGB of the left and of the right gel image (``config.in_channels``
#: adds the four shear channels when ``config.use_shear``).
IN_CHANNELS = 3 * NUM_FINGERS

#: Log-variance is clamped to this range before ``exp`` (numerical safety only).
LOGVAR_CLAMP = (-20.0, 10.0)


def conv_shapes(h0: int, w0: int) -> tuple[tuple[int, int], tuple[int, int], tuple[int, int]]:
    """Spatial sizes ``(input, after stage 1, after stage 2)`` of the encoder."""
    h1, w1 = h0 // 2, w0 // 2
    h2, w2 = h1 // 2, w1 // 2
    return (h0, w0), (h1, w1), (h2, w2)


class IHPNet(nn.Module):
    """Convolutional VAE + MLP pose predictor (paper's IHP).

    Args:
        config: :class:`~gromp_policies.inhand.config.IHPConfig` giving input size and widths.

    Shapes: input ``x`` is ``(B, 6, h, w)`` with ``(h, w) = config.input_hw``; the predictor
    returns normalised ``(y, z, theta)`` ``(B, 3)``; the decoder returns ``(B, 6, h, w)``.
    """

    def __init__(self, config: IHPConfig) -> None:
        super().__init__()
        self.config = config
        c1, c2 = config.conv_channels
        (h0, w0), (h1, w1), (h2, w2) = conv_shapes(*config.input_hw)
        self.input_hw = (h0, w0)
        self.feature_shape = (c2, h2, w2)
        self.flat_dim = c2 * h2 * w2

        self.in_channels = config.in_channels
        self.encoder_conv = nn.Sequential(
            nn.Conv2d(self.in_channels, c1, kernel_size=3, padding=1),
            nn.ReLU(),
            nn.MaxPool2d(2),
            nn.Conv2d(c1, c2, kernel_size=3, padding=1),
            nn.ReLU(),
            nn.MaxPool2d(2),
            nn.Flatten(),
        )
        self.encoder_fc = nn.Sequential(nn.Linear(self.flat_dim, config.enc_hidden), nn.ReLU())
        self.fc_mu = nn.Linear(config.enc_hidden, config.latent_dim)
        self.fc_logvar = nn.Linear(config.enc_hidden, config.latent_dim)

        self.predictor = nn.Sequential(
            nn.Linear(config.latent_dim, config.pred_hidden),
            nn.ReLU(),
            nn.Linear(config.pred_hidden, config.out_dims),
        )

        self.decoder_fc = nn.Sequential(
            nn.Linear(config.latent_dim, config.dec_hidden),
            nn.ReLU(),
            nn.Linear(config.dec_hidden, self.flat_dim),
            nn.ReLU(),
        )
        self.decoder_conv = nn.Sequential(
            nn.ConvTranspose2d(
                c2, c1, 4, stride=2, padding=1, output_padding=(h1 - 2 * h2, w1 - 2 * w2)
            ),
            nn.ReLU(),
            nn.ConvTranspose2d(
                c1,
                self.in_channels,
                4,
                stride=2,
                padding=1,
                output_padding=(h0 - 2 * h1, w0 - 2 * w1),
            ),
        )
        self.output_activation = torch.sigmoid if config.input_mode == "raw" else torch.tanh

    def _check_input(self, x: torch.Tensor) -> None:
        _check_input(x, self.in_channels, self.input_hw, type(self).__name__)

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, 6, h, w)`` -> ``(mu, logvar)``, each ``(B, latent_dim)``."""
        self._check_input(x)
        feat = self.encoder_fc(self.encoder_conv(x))
        logvar = self.fc_logvar(feat).clamp(*LOGVAR_CLAMP)
        return self.fc_mu(feat), logvar

    @staticmethod
    def reparameterize(
        mu: torch.Tensor, logvar: torch.Tensor, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Sample ``z = mu + sigma * eps`` with ``eps ~ N(0, I)``."""
        eps = torch.randn(mu.shape, generator=generator, device=mu.device, dtype=mu.dtype)
        return mu + torch.exp(0.5 * logvar) * eps

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """Latent ``(B, latent_dim)`` -> reconstruction ``(B, 6, h, w)``."""
        feat = self.decoder_fc(z).view(-1, *self.feature_shape)
        return self.output_activation(self.decoder_conv(feat))

    def predict_pose(self, z: torch.Tensor) -> torch.Tensor:
        """Latent ``(B, latent_dim)`` -> normalised ``(y, z, theta)`` ``(B, 3)``."""
        return self.predictor(z)

    def forward(
        self,
        x: torch.Tensor,
        sample: bool = True,
        generator: torch.Generator | None = None,
    ) -> dict[str, torch.Tensor]:
        """Full pass. ``sample=False`` uses ``mu`` as the latent (deterministic).

        Returns:
            dict with ``"mu"``, ``"logvar"``, ``"z"`` ``(B, latent_dim)``, ``"pose"``
            ``(B, 3)`` (normalised) and ``"recon"`` ``(B, 6, h, w)``.
        """
        mu, logvar = self.encode(x)
        z = self.reparameterize(mu, logvar, generator) if sample else mu
        return {
            "mu": mu,
            "logvar": logvar,
            "z": z,
            "pose": self.predict_pose(z),
            "recon": self.decode(z),
        }

    @torch.no_grad()
    def infer(self, x: torch.Tensor) -> torch.Tensor:
        """Deterministic pose estimate from ``mu`` (no sampling, no decoder): ``(B, 3)``."""
        mu, _ = self.encode(x)
        return self.predict_pose(mu)

    @torch.no_grad()
    def infer_with_std(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``(infer(x), None)``: the paper's network predicts no uncertainty."""
        return self.infer(x), None


def _check_input(x: torch.Tensor, channels: int, hw: tuple[int, int], name: str) -> None:
    if x.ndim != 4 or x.shape[1] != channels or tuple(x.shape[2:]) != hw:
        raise ValueError(
            f"{name} expects input (B, {channels}, {hw[0]}, {hw[1]}), got {tuple(x.shape)}"
        )


class IHPConvNet(nn.Module):
    """Plain convolutional regressor with a per-estimate uncertainty (``model="cnn"``).

    Three 3x3 convolutions (ReLU; a 2x max-pool after the second), a hidden linear layer and
    a linear head giving the normalised pose mean ``(B, 3)`` and its log standard deviation
    ``(B, 3)`` (trained with the Gaussian negative log-likelihood, ``pose_loss="nll"``). Shapes
    for the cell-grid input ``(B, C, 13, 18)`` of ``downsample=8``: ``(B, c1, 13, 18)``,
    ``(B, c2, 6, 9)`` after the pool, ``(B, c3, 6, 9)``, flattened, ``(B, cnn_hidden)``,
    ``(B, 6)``.

    Args:
        config: gives the input size (``input_hw``, ``in_channels``) and the widths
            (``cnn_channels``, ``cnn_hidden``).
    """

    def __init__(self, config: IHPConfig) -> None:
        super().__init__()
        self.config = config
        c1, c2, c3 = config.cnn_channels
        h, w = config.input_hw
        self.input_hw = (h, w)
        self.in_channels = config.in_channels
        self.features = nn.Sequential(
            nn.Conv2d(self.in_channels, c1, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(c1, c2, 3, padding=1),
            nn.ReLU(),
            nn.MaxPool2d(2),
            nn.Conv2d(c2, c3, 3, padding=1),
            nn.ReLU(),
            nn.Flatten(),
        )
        self.flat_dim = c3 * (h // 2) * (w // 2)
        self.head = nn.Sequential(
            nn.Linear(self.flat_dim, config.cnn_hidden),
            nn.ReLU(),
            nn.Linear(config.cnn_hidden, 2 * config.out_dims),
        )
        self.out_dims = config.out_dims

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """``(B, C, h, w)`` -> ``{"pose": (B, D), "log_std": (B, D)}`` (normalised units;
        ``D = config.out_dims``)."""
        _check_input(x, self.in_channels, self.input_hw, type(self).__name__)
        out = self.head(self.features(x))
        d = self.out_dims
        return {"pose": out[:, :d], "log_std": out[:, d:].clamp(*LOG_STD_CLAMP)}

    @torch.no_grad()
    def infer(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised pose estimate ``(B, 3)``."""
        return self.forward(x)["pose"]

    @torch.no_grad()
    def infer_with_std(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Normalised pose estimate and its standard deviation, each ``(B, 3)``."""
        out = self.forward(x)
        return out["pose"], out["log_std"].exp()


#: Range of the predicted log standard deviation (normalised units) of :class:`IHPConvNet`.
LOG_STD_CLAMP = (-7.0, 3.0)


def build_net(config: IHPConfig) -> IHPNet | IHPConvNet:
    """The network ``config.model`` names: ``"vae"`` (the paper's) or ``"cnn"``."""
    if config.model == "vae":
        return IHPNet(config)
    return IHPConvNet(config)


def gaussian_nll(pose: torch.Tensor, log_std: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean Gaussian negative log-likelihood (without the constant) of ``target (B, 3)``."""
    return (0.5 * ((target - pose) * torch.exp(-log_std)).pow(2) + log_std).mean()


def cnn_loss(
    out: dict[str, torch.Tensor], target: torch.Tensor, config: IHPConfig
) -> dict[str, torch.Tensor]:
    """Loss of :class:`IHPConvNet`: ``pose_loss`` on the mean (``"nll"`` also fits the std).

    The Gaussian negative log-likelihood weights each frame's squared error by its predicted
    inverse variance, which makes it robust to the few frames that no estimate gets right
    (it fits the median-like bulk; the mean absolute error is what the benchmarks score). The
    other losses train the mean only (the std head then stays untrained).

    Returns ``"loss"``, ``"pose"`` (the mean squared error of the mean) and ``"l1"`` (its mean
    absolute error), both in normalised units, for monitoring and model selection.
    """
    mse = F.mse_loss(out["pose"], target)
    l1 = F.l1_loss(out["pose"], target)
    if config.pose_loss == "nll":
        loss = gaussian_nll(out["pose"], out["log_std"], target)
    elif config.pose_loss == "mse":
        loss = mse
    elif config.pose_loss == "l1":
        loss = F.l1_loss(out["pose"], target)
    else:
        loss = F.smooth_l1_loss(out["pose"], target)
    return {"loss": config.w_pose * loss, "pose": mse, "l1": l1.detach()}


def kl_to_standard_normal(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """``KL(N(mu, diag(exp(logvar))) || N(0, I))`` summed over latent dims, mean over batch."""
    return (-0.5 * (1.0 + logvar - mu.pow(2) - logvar.exp()).sum(dim=1)).mean()


def ihp_loss(
    out: dict[str, torch.Tensor],
    x: torch.Tensor,
    target: torch.Tensor,
    config: IHPConfig,
) -> dict[str, torch.Tensor]:
    """The paper's ``L_ihp = w_rec * rec + w_kl * KL + w_pose * pose``.

    Args:
        out: output of :meth:`IHPNet.forward`.
        x: the network input ``(B, 6, h, w)`` (reconstruction target).
        target: normalised ground-truth poses ``(B, 3)``.
        config: gives the weights and the regression loss kind.

    Returns:
        dict with ``"loss"`` (the weighted total) and the unweighted ``"rec"`` (mean squared
        error per pixel), ``"kl"`` and ``"pose"`` terms.
    """
    rec = F.mse_loss(out["recon"], x)
    kl = kl_to_standard_normal(out["mu"], out["logvar"])
    if config.pose_loss in ("mse", "nll"):
        pose = F.mse_loss(out["pose"], target)
    elif config.pose_loss == "l1":
        pose = F.l1_loss(out["pose"], target)
    else:
        pose = F.smooth_l1_loss(out["pose"], target)
    loss = config.w_rec * rec + config.w_kl * kl + config.w_pose * pose
    l1 = F.l1_loss(out["pose"], target).detach()
    return {"loss": loss, "rec": rec, "kl": kl, "pose": pose, "l1": l1}
