"""The image trunk's and image decoder's conv layers (``conv_layers``): shapes, checks and saving."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_aerr import SAC, AERRPolicy
from sb3_aerr.common.torch_layers import (
    CONV_LAYERS,
    AERRCnnExtractor,
    ImageDecoder,
    SubPixelUpsample,
    conv_spec,
    default_channels,
    validate_conv_layers,
)
from sb3_aerr.sac.policies import PATCH_LAYERS
from tests.test_settings import tiny_image_model

STRIDE2 = [[4, 2, 1]] * 4


@pytest.mark.parametrize(("size", "features"), [(36, (2, 2)), (64, (4, 4)), (84, (5, 5))])
def test_stride2_layers_halve_the_image_and_the_decoder_mirrors_them(size, features):
    space = gym.spaces.Box(0, 255, (1, size, size), np.uint8)
    assert [layer[1:] for layer in conv_spec(size, size, STRIDE2)] == [(2, 1)] * 4
    trunk = AERRCnnExtractor(space, features_dim=8, channels=(2, 2, 2, 5), conv_layers=STRIDE2)
    assert (
        trunk.linear[0].in_features == 5 * features[0] * features[1]
    )  # 36 -> 18 -> 9 -> 4 -> 2; 84 -> 42 -> 21 -> 10 -> 5
    decoder = ImageDecoder(8, (1, size, size), (2, 2, 2, 5), conv_layers=STRIDE2)
    with th.no_grad():
        out = decoder(th.randn(3, 8))
    assert out.shape == (3, 1, size, size) and float(out.min()) >= 0 and float(out.max()) <= 1


def test_default_layers_are_unchanged():
    # 84 px: 8x8/4 -> 20, 4x4/2 -> 9, 3x3/1 -> 7, 3x3/1 -> 5; 36 px pads the 3x3 layers below 5 a side
    assert conv_spec(84, 84) == [(8, 4, 0), (4, 2, 0), (3, 1, 0), (3, 1, 0)]
    assert conv_spec(36, 36) == [(8, 4, 0), (4, 2, 0), (3, 1, 1), (3, 1, 1)]
    assert validate_conv_layers(CONV_LAYERS) == ((8, 4), (4, 2), (3, 1), (3, 1))


@pytest.mark.parametrize(
    ("conv_layers", "match"),
    [
        ([], "non-empty"),
        ("stride2", "non-empty"),
        ([[4]], r"\[kernel, stride\]"),
        ([[4, 0]], r"\[kernel, stride\]"),
        ([[4, 2, -1]], r"\[kernel, stride\]"),
        ([[4.0, 2]], r"\[kernel, stride\]"),
    ],
)
def test_bad_conv_layers_are_refused(conv_layers, match):
    with pytest.raises(ValueError, match=match):
        validate_conv_layers(conv_layers)


def test_channels_must_match_the_layers_and_small_images_are_refused():
    space = gym.spaces.Box(0, 255, (1, 36, 36), np.uint8)
    with pytest.raises(ValueError, match="channels must have 3 entries"):
        AERRCnnExtractor(space, channels=(4, 4, 4, 4), conv_layers=[[4, 2, 1]] * 3)
    with pytest.raises(ValueError, match="image_channels must have 3 entries"):
        ImageDecoder(8, (1, 36, 36), (4, 4, 4, 4), conv_layers=[[4, 2, 1]] * 3)
    with pytest.raises(ValueError, match="too small"):
        AERRCnnExtractor(space, channels=(4,) * 6, conv_layers=[[4, 2, 0]] * 6)


def test_policy_conv_layers_reach_trunk_and_decoder_and_survive_saving(tmp_path):
    model = tiny_image_model(
        conv_layers=[[4, 2, 1], [4, 2, 1], [3, 1, 1]],
        features_extractor_kwargs=dict(features_dim=16, channels=(4, 4, 4)),
        image_channels=(4, 4, 4),
    )
    trunk_convs = [m for m in model.policy.aerr.trunk.cnn if isinstance(m, th.nn.Conv2d)]
    assert [(c.kernel_size[0], c.stride[0], c.padding[0]) for c in trunk_convs] == [(4, 2, 1), (4, 2, 1), (3, 1, 1)]
    model.learn(40)
    model.save(tmp_path / "m.zip")
    loaded = SAC.load(tmp_path / "m.zip", device="cpu")
    loaded_convs = [m for m in loaded.policy.aerr.trunk.cnn if isinstance(m, th.nn.Conv2d)]
    assert [c.stride[0] for c in loaded_convs] == [2, 2, 1]
    with th.no_grad():
        np.testing.assert_allclose(
            loaded.policy.aerr.decode(th.zeros(1, 8)).observations["obs"].numpy(),
            model.policy.aerr.decode(th.zeros(1, 8)).observations["obs"].numpy(),
        )


def test_conv_layers_given_twice_must_agree():
    with pytest.raises(ValueError, match="differ"):
        tiny_image_model(
            conv_layers=STRIDE2,
            features_extractor_kwargs=dict(features_dim=16, channels=(4, 4, 4, 4), conv_layers=CONV_LAYERS),
            image_channels=(4, 4, 4, 4),
        )
    model = tiny_image_model(  # the same layers in the extractor's kwargs only: the decoder mirrors them
        features_extractor_kwargs=dict(features_dim=16, channels=(4, 4, 4, 4), conv_layers=STRIDE2),
        image_channels=(4, 4, 4, 4),
    )
    deconv = [m for m in model.policy.aerr.observation_heads["obs"].deconv if isinstance(m, th.nn.ConvTranspose2d)]
    assert [c.stride[0] for c in deconv] == [2, 2, 2]
    # layers other than the default, in the extractor's kwargs only: the model's saved settings follow them
    model = tiny_image_model(
        features_extractor_kwargs=dict(features_dim=16, channels=(4, 4, 4, 4), conv_layers=CONV_LAYERS),
        image_channels=(4, 4, 4, 4),
    )
    deconv = [m for m in model.policy.aerr.observation_heads["obs"].deconv if isinstance(m, th.nn.ConvTranspose2d)]
    assert [c.stride[0] for c in deconv] == [1, 1, 2]
    assert validate_conv_layers(model.policy_kwargs["conv_layers"]) == validate_conv_layers(CONV_LAYERS)
    assert isinstance(model.policy, AERRPolicy)


def test_a_subclass_of_the_image_trunk_shares_the_layers_with_the_decoder():
    class Trunk(AERRCnnExtractor):
        pass

    model = tiny_image_model(
        conv_layers=STRIDE2,
        features_extractor_class=Trunk,
        features_extractor_kwargs=dict(features_dim=16, channels=(4, 4, 4, 4)),
        image_channels=(4, 4, 4, 4),
    )
    trunk_convs = [m for m in model.policy.aerr.trunk.cnn if isinstance(m, th.nn.Conv2d)]
    deconv = [m for m in model.policy.aerr.observation_heads["obs"].deconv if isinstance(m, th.nn.ConvTranspose2d)]
    assert isinstance(model.policy.aerr.trunk, Trunk)
    assert [c.stride[0] for c in trunk_convs] == [2, 2, 2, 2] and [c.stride[0] for c in deconv] == [2, 2, 2]
    with pytest.raises(ValueError, match="differ"):  # and is checked as the built-in trunk is
        tiny_image_model(
            conv_layers=STRIDE2,
            features_extractor_class=Trunk,
            features_extractor_kwargs=dict(features_dim=16, channels=(4, 4, 4, 4), conv_layers=CONV_LAYERS),
            image_channels=(4, 4, 4, 4),
        )


@pytest.mark.parametrize(("size", "grid"), [(36, (9, 4, 2)), (64, (16, 8, 4)), (84, (21, 10, 5))])
def test_patch_layers_start_on_4x4_blocks_and_the_decoder_ends_at_the_image(size, grid):
    space = gym.spaces.Box(0, 255, (1, size, size), np.uint8)
    trunk = AERRCnnExtractor(space, features_dim=8, conv_layers=PATCH_LAYERS)
    convs = [m for m in trunk.cnn if isinstance(m, th.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [32, 64, 64]  # default_channels(3)
    sides, x = [], th.zeros(1, *space.shape)
    for layer in trunk.cnn:
        x = layer(x)
        if isinstance(layer, th.nn.Conv2d):
            sides.append(x.shape[-1])
    assert tuple(sides) == grid and convs[0].kernel_size == (4, 4) and convs[0].stride == (4, 4)
    decoder = ImageDecoder(8, (1, size, size), conv_layers=PATCH_LAYERS)
    image_layer = decoder.deconv[-2]  # the sub-pixel conv, before the sigmoid
    assert isinstance(image_layer, SubPixelUpsample) and image_layer.shuffle.upscale_factor == 4
    assert image_layer.conv.in_channels == 32  # the patch grid's filters draw each block's 16 pixels
    with th.no_grad():
        assert decoder(th.randn(2, 8)).shape == (2, 1, size, size)


def test_default_channels_follow_the_number_of_layers(tmp_path):
    assert default_channels(3) == (32, 64, 64) and default_channels(4) == (32, 64, 64, 64)
    # Four layers and no filters given: the filters of before (the file records its conv_layers)
    model = tiny_image_model(conv_layers=STRIDE2, features_extractor_kwargs=dict(features_dim=16), image_channels=None)
    deconv = [m for m in model.policy.aerr.observation_heads["obs"].deconv if isinstance(m, th.nn.ConvTranspose2d)]
    assert [c.in_channels for c in deconv] == [64, 64, 64]
    assert [c.out_channels for c in model.policy.aerr.trunk.cnn if isinstance(c, th.nn.Conv2d)] == [32, 64, 64, 64]
    model.save(tmp_path / "m.zip")
    loaded = SAC.load(tmp_path / "m.zip", device="cpu")
    assert loaded.policy.aerr_kwargs["image_channels"] == (32, 64, 64, 64)
    assert [c.stride[0] for c in loaded.policy.aerr.trunk.cnn if isinstance(c, th.nn.Conv2d)] == [2, 2, 2, 2]
