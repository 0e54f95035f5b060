"""Networks and builders: shapes, specs, keys, save/load, bad input, Hydra configs, docs."""

import doctest
import importlib
import io
import subprocess
import sys
import textwrap

import pytest
import torch
from hydra import compose, initialize_config_module
from hydra.utils import instantiate
from tensordict import TensorDict
from tensordict.nn import InteractionType, set_interaction_type
from torchrl.data import Categorical, Composite, MultiOneHot, OneHot, Unbounded

from peg_torchrl.modules import (
    ConvWindowPolicy,
    Discriminator,
    MLPWindowPolicy,
    TypedOneHotCategorical,
    ValueNet,
    action_count,
    make_actor,
    make_conv_actor,
    make_discriminator,
    make_mlp_actor,
    make_value_operator,
)

T, D, H, A = 16, 12, 4, 4
BATCHES = [(), (5,), (3, 7)]


@pytest.fixture(autouse=True)
def one_thread():
    """Small networks on a shared 2-core machine: intra-op threads only contend."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def obs_spec(batch=()):
    return Composite(observation=Unbounded((*batch, T, D)), action_history=Unbounded((*batch, H, A)),
                     shape=batch)


def one_hot(batch, n=A):
    return torch.nn.functional.one_hot(torch.randint(n, batch), n).float()


# --- import isolation ---------------------------------------------------------------

def _run(code: str) -> str:
    result = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


def test_packages_work_without_mujoco_or_dm_control():
    # Both made unimportable (so any import of them, or of peg_torchrl.envs, by our packages
    # fails): a user without MuJoCo can still build and train with ours. With MuJoCo
    # installed, torchrl.envs itself imports the mujoco package (it probes for mujoco.mjx),
    # so the check is what ours add on top of torchrl.
    out = _run("""
        import sys
        sys.modules["mujoco"] = None
        sys.modules["dm_control"] = None
        import torch
        import torchrl.envs, torchrl.modules, torchrl.objectives
        from tensordict import TensorDict
        from torchrl.data import Composite, OneHot, Unbounded
        before = set(sys.modules)
        import peg_torchrl.modules as m, peg_torchrl.objectives as o
        spec = Composite(observation=Unbounded((16, 12)), action_history=Unbounded((4, 4)))
        disc = m.make_discriminator(spec, OneHot(4))
        def side(n):
            return TensorDict(observation=torch.randn(n, 16, 12), action=torch.eye(4)[[0] * n],
                              batch_size=[n])
        o.DiscriminatorLoss(disc)(TensorDict(expert=side(4), policy=side(4)))["loss_discriminator"].backward()
        m.make_conv_actor(spec, OneHot(4))(spec.rand((2,)))
        added = set(sys.modules) - before
        print(sorted(k for k in added if k.startswith(("mujoco", "dm_control", "peg_torchrl.envs", "hydra"))))
    """)
    assert out.strip() == "[]"


# --- docs ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["policy", "value", "discriminator", "builders", "distributions"])
def test_docstring_examples_run(name):
    module = importlib.import_module(f"peg_torchrl.modules.{name}")
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0
    assert result.failed == 0


# --- shapes -------------------------------------------------------------------------

@pytest.mark.parametrize("batch", BATCHES)
def test_network_shapes(batch):
    obs, hist = torch.randn(*batch, T, D), one_hot((*batch, H))
    assert ConvWindowPolicy(T, D, A, H)(obs, hist).shape == (*batch, A)
    assert MLPWindowPolicy((T, D), A, H)(obs, hist).shape == (*batch, A)
    assert ValueNet((T, D), A, H)(obs, hist).shape == (*batch, 1)
    assert Discriminator((T, D), A)(obs, one_hot(batch)).shape == (*batch, 1)
    dac = Discriminator((T, D), A, absorbing=True)
    assert dac(obs, one_hot(batch), torch.ones(*batch, 1)).shape == (*batch, 1)


@pytest.mark.parametrize("batch", BATCHES)
@pytest.mark.parametrize("builder", [make_conv_actor, make_mlp_actor])
def test_actor_keys_and_shapes(builder, batch):
    actor = builder(obs_spec(), OneHot(A))
    td = actor(obs_spec().rand(batch))
    assert td["logits"].shape == (*batch, A)
    assert td["action"].shape == (*batch, A)
    assert td["action_log_prob"].shape == batch
    assert (td["action"].sum(-1) == 1).all()
    log_prob = torch.log_softmax(td["logits"], -1).gather(-1, td["action"].long().argmax(-1, keepdim=True))
    torch.testing.assert_close(td["action_log_prob"], log_prob.squeeze(-1))
    critic = make_value_operator(obs_spec(), OneHot(A))
    assert critic(td)["state_value"].shape == (*batch, 1)


def test_batched_env_specs_give_the_same_networks():
    actor = make_conv_actor(obs_spec((8,)), OneHot(A, shape=(8, A)))
    net = actor.module[0].module
    assert (net.window, net.n_features, net.history, net.n_actions) == (T, D, H, A)
    assert actor(obs_spec((8,)).rand())["action"].shape == (8, A)


@pytest.mark.parametrize("spec, dtype", [(OneHot(A), torch.bool), (OneHot(A, dtype=torch.int64), torch.int64),
                                         (MultiOneHot([A]), torch.bool)])
def test_sampled_action_has_the_spec_dtype(spec, dtype):
    actor = make_conv_actor(obs_spec(), spec)
    for interaction in (InteractionType.RANDOM, InteractionType.DETERMINISTIC):
        with set_interaction_type(interaction):
            action = actor(obs_spec().rand((6,)))["action"]
        assert action.dtype == dtype and (action.sum(-1) == 1).all()


def test_categorical_spec_gives_index_actions():
    actor = make_conv_actor(obs_spec(), Categorical(A))
    td = actor(obs_spec().rand((6,)))
    assert td["action"].shape == (6,) and td["action"].dtype == torch.int64
    assert td["action_log_prob"].shape == (6,)
    assert action_count(Categorical(A)) == (A, False) and action_count(OneHot(A)) == (A, True)


def test_deterministic_mode_is_the_argmax():
    actor = make_conv_actor(obs_spec(), OneHot(A))
    with set_interaction_type(InteractionType.DETERMINISTIC):
        td = actor(obs_spec().rand((32,)))
    torch.testing.assert_close(td["action"].long().argmax(-1), td["logits"].argmax(-1))


def test_history_is_optional_and_read_when_present():
    no_hist = Composite(observation=Unbounded((T, D)))
    actor = make_conv_actor(no_hist, OneHot(A))
    assert actor.module[0].in_keys == ["observation"]
    assert actor(no_hist.rand((2,)))["action"].shape == (2, A)
    # With a history the logits depend on it.
    net = ConvWindowPolicy(T, D, A, H, hidden=(16,))
    torch.nn.init.normal_(net.head[-1].weight)
    obs = torch.randn(T, D)
    assert not torch.allclose(net(obs, torch.zeros(H, A)), net(obs, one_hot((H,))))
    # Integer and bool one-hot histories (what torchrl's LastAction stores) are cast.
    hist = one_hot((H,))
    torch.testing.assert_close(net(obs, hist.long()), net(obs, hist))
    torch.testing.assert_close(net(obs, hist.bool()), net(obs, hist))


def test_conv_policy_sees_the_time_order():
    net = ConvWindowPolicy(T, D, A, 0, channels=(8,), kernel_size=3, hidden=(16,))
    torch.nn.init.normal_(net.head[-1].weight)
    obs = torch.randn(T, D)
    assert not torch.allclose(net(obs), net(obs.flip(0)))
    assert net.conv[0].in_channels == D and net.conv[0].kernel_size == (3,)


# --- save / load --------------------------------------------------------------------

def _roundtrip(module, fresh):
    buffer = io.BytesIO()
    torch.save(module.state_dict(), buffer)
    buffer.seek(0)
    fresh.load_state_dict(torch.load(buffer))
    return fresh


def test_trained_modules_save_and_load():
    torch.manual_seed(0)
    actor = make_conv_actor(obs_spec(), OneHot(A))
    critic = make_value_operator(obs_spec(), OneHot(A))
    disc = make_discriminator(obs_spec(), OneHot(A), spectral_norm=True)
    data = obs_spec().rand((64,)).set("action", one_hot((64,)))
    params = list(actor.parameters()) + list(critic.parameters()) + list(disc.parameters())
    opt = torch.optim.Adam(params, lr=1e-2)
    for _ in range(5):
        loss = (-torch.log_softmax(actor(data.clone())["logits"], -1) * data["action"]).sum(-1).mean()
        loss = loss + critic(data.clone())["state_value"].pow(2).mean() + disc(data.clone())["d_logit"].mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    torch.manual_seed(1)
    loaded = [_roundtrip(actor, make_conv_actor(obs_spec(), OneHot(A))),
              _roundtrip(critic, make_value_operator(obs_spec(), OneHot(A))),
              _roundtrip(disc, make_discriminator(obs_spec(), OneHot(A), spectral_norm=True))]
    test = obs_spec().rand((16,)).set("action", one_hot((16,)))
    disc.eval()
    loaded[2].eval()  # spectral norm: no power iteration, so both use the stored vectors
    with torch.no_grad():
        for module, other, key in zip((actor, critic, disc), loaded, ("logits", "state_value", "d_logit")):
            torch.testing.assert_close(module(test.clone())[key], other(test.clone())[key])


# --- bad input ----------------------------------------------------------------------

def test_bad_observation_names_key_shape_and_dtype():
    actor = make_conv_actor(obs_spec(), OneHot(A))
    td = obs_spec().rand((2,))
    with pytest.raises(ValueError, match=r"'observation' has shape \[2, 16, 10\]: expected \[\*B, 16, 12\]"):
        actor(td.clone().set("observation", torch.randn(2, 16, 10)))
    with pytest.raises(TypeError, match=r"'observation' has dtype torch.int64: expected a floating"):
        actor(td.clone().set("observation", torch.zeros(2, 16, 12, dtype=torch.long)))
    bad = td.clone()
    bad["observation"][1, 3, 0] = float("nan")
    with pytest.raises(ValueError, match=r"'observation' holds NaN or inf values"):
        actor(bad)
    with pytest.raises(ValueError, match=r"'action_history' has shape \[2, 3, 4\]: expected \[\*B, 4, 4\]"):
        actor(td.clone().set("action_history", torch.zeros(2, 3, 4)))


def test_finite_check_catches_inf_and_passes_huge_finite_values():
    # The check is one sum on the hot path: an inf input must still be caught, and finite
    # values whose sum overflows float32 must not be mistaken for inf.
    from peg_torchrl.modules.common import check_float_input

    check_float_input("x", torch.full((2, 16, 12), 3e38), (16, 12))
    x = torch.zeros(2, 16, 12)
    x[1, 2, 3] = float("-inf")
    with pytest.raises(ValueError, match=r"'x' holds NaN or inf values"):
        check_float_input("x", x, (16, 12))
    x[1, 2, 3], x[0, 0, 0] = float("inf"), float("-inf")  # inf - inf: the sum is NaN
    with pytest.raises(ValueError, match=r"'x' holds NaN or inf values"):
        check_float_input("x", x, (16, 12))


def test_discriminator_rejects_index_and_non_one_hot_actions():
    disc = make_discriminator(obs_spec(), OneHot(A), action_key="act")
    obs = torch.randn(3, T, D)
    with pytest.raises(ValueError, match=r"'act' has shape \[3\] and dtype torch.int64: expected a float "
                                         r"one-hot \[\*B, 4\]"):
        disc(TensorDict(observation=obs, act=torch.tensor([0, 1, 2]), batch_size=[3]))
    with pytest.raises(ValueError, match=r"'act' has dtype torch.int64 but is not a one-hot"):
        disc(TensorDict(observation=obs, act=torch.full((3, 4), 2), batch_size=[3]))
    nan = one_hot((3,))
    nan[0, 0] = float("nan")
    with pytest.raises(ValueError, match=r"'act' holds NaN"):
        disc(TensorDict(observation=obs, act=nan, batch_size=[3]))
    exact = one_hot((3,))
    out = [disc(TensorDict(observation=obs, act=a, batch_size=[3]))["d_logit"]
           for a in (exact, exact.long(), exact.bool())]
    torch.testing.assert_close(out[0], out[1])
    torch.testing.assert_close(out[0], out[2])


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="kernel_size=9 with 2 conv layers does not fit a window of 16"):
        ConvWindowPolicy(T, D, channels=(8, 8), kernel_size=9)
    with pytest.raises(ValueError, match="activation='swish' is invalid"):
        ConvWindowPolicy(T, D, activation="swish")
    with pytest.raises(ValueError, match="history=-1 is invalid"):
        MLPWindowPolicy((T, D), history=-1)
    with pytest.raises(ValueError, match=r"hidden=\(0,\) is invalid"):
        ValueNet((T, D), hidden=(0,))
    with pytest.raises(ValueError, match="distribution='categorical' does not match action_spec OneHot"):
        make_conv_actor(obs_spec(), OneHot(A), distribution="categorical")
    with pytest.raises(TypeError, match="action_spec is a UnboundedContinuous"):
        make_conv_actor(obs_spec(), Unbounded((A,)))
    with pytest.raises(KeyError, match="observation_spec has no entry 'pixels'"):
        make_conv_actor(obs_spec(), OneHot(A), observation_key="pixels")
    with pytest.raises(ValueError, match=r"observation_spec\['action_history'\] has shape \[4, 4\]: "
                                         r"expected \[H, 6\]"):
        make_conv_actor(obs_spec(), OneHot(6))
    with pytest.raises(ValueError, match="network has n_actions=4: action_spec has 6"):
        make_actor(MLPWindowPolicy((T, D), 4, 0), OneHot(6), in_keys=["observation"])


def test_typed_one_hot_log_prob_accepts_any_dtype():
    dist = TypedOneHotCategorical(logits=torch.randn(5, A), dtype=torch.bool)
    sample = dist.sample()
    assert sample.dtype == torch.bool
    for value in (sample, sample.long(), sample.float()):
        torch.testing.assert_close(dist.log_prob(value), torch.log_softmax(dist.logits, -1)[sample])


# --- Hydra --------------------------------------------------------------------------

@pytest.mark.parametrize("model, net_type", [("conv", ConvWindowPolicy), ("mlp", MLPWindowPolicy)])
def test_hydra_configs_build_the_modules(model, net_type):
    from peg_torchrl.conf_schema import register

    register()
    with initialize_config_module("peg_torchrl.conf", version_base="1.3"):
        cfg = compose(overrides=[f"+model={model}", "+discriminator=mlp", "model.policy.hidden=[32]",
                                 "discriminator.spectral_norm=true"])
    actor = instantiate(cfg.model.policy)(obs_spec(), OneHot(A))
    critic = instantiate(cfg.model.value)(obs_spec(), OneHot(A))
    disc = instantiate(cfg.discriminator)(obs_spec(), OneHot(A))
    net = actor.module[0].module
    assert isinstance(net, net_type)
    assert [m.out_features for m in net.modules() if isinstance(m, torch.nn.Linear)] == [32, A]
    assert isinstance(disc.module, Discriminator) and disc.module.spectral_norm
    td = actor(obs_spec().rand((3,))).set("action", one_hot((3,)))
    assert critic(td)["state_value"].shape == (3, 1) and disc(td)["d_logit"].shape == (3, 1)


def test_hydra_rejects_a_wrong_type():
    from hydra.errors import ConfigCompositionException

    from peg_torchrl.conf_schema import register

    register()
    with initialize_config_module("peg_torchrl.conf", version_base="1.3"):
        with pytest.raises(ConfigCompositionException):
            compose(overrides=["+model=conv", "model.policy.kernel_size=big"])
