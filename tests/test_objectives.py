"""Losses against hand-computed references, what they learn, bad input, GAIL's groups,
BC on the scripted expert's demos, and reuse in a plain TorchRL loop on cartpole."""

import doctest
import importlib
import inspect

import pytest
import torch
import torch.nn.functional as F
from hydra.utils import instantiate
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Composite, OneHot, Unbounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from peg_torchrl.modules import make_conv_actor, make_discriminator, make_value_operator
from peg_torchrl.objectives import (
    GAIL,
    REWARD_FORMS,
    DiscreteBCLoss,
    DiscriminatorLoss,
    DiscriminatorReward,
    reward_from_logit,
)

T, D, H, A = 16, 12, 4, 4


@pytest.fixture(autouse=True)
def one_thread():
    """Small networks on a shared 2-core machine: intra-op threads only contend."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def window_spec():
    return Composite(observation=Unbounded((T, D)), action_history=Unbounded((H, A)))


def samples(n, obs_shape=(3,), n_actions=2, shift=0.0):
    action = F.one_hot(torch.randint(n_actions, (n,)), n_actions).float()
    return TensorDict(observation=torch.randn(n, *obs_shape) + shift, action=action, batch_size=[n])


def small_disc(obs_shape=(3,), n_actions=2, hidden=(8,), **kwargs):
    return make_discriminator(Composite(observation=Unbounded(obs_shape)), OneHot(n_actions), hidden=hidden,
                              **kwargs)


class Recorder(nn.Module):
    """A linear discriminator that keeps the inputs of each call."""

    def __init__(self, n_in, absorbing=False):
        super().__init__()
        self.linear = nn.Linear(n_in + int(absorbing), 1)
        self.calls = []

    def forward(self, observation, action, absorbing=None):
        inputs = [observation.flatten(1), action.float()] + ([absorbing] if absorbing is not None else [])
        self.calls.append([x.detach().clone() for x in inputs])
        return self.linear(torch.cat(inputs, -1))


def recording_disc(n_obs=3, n_actions=2, absorbing=False):
    keys = ["observation", "action"] + (["absorbing"] if absorbing else [])
    return TensorDictModule(Recorder(n_obs + n_actions, absorbing), in_keys=keys, out_keys=["d_logit"])


def sides(expert, policy):
    return TensorDict(expert=expert, policy=policy)


# --- docs ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["discriminator", "reward", "gail", "bc"])
def test_docstring_examples_run(name):
    module = importlib.import_module(f"peg_torchrl.objectives.{name}")
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0
    assert result.failed == 0


# --- DiscriminatorLoss: references ----------------------------------------------------

def _bce64(logit, target):
    p = torch.sigmoid(logit.double())
    return -(target * torch.log(p) + (1 - target) * torch.log(1 - p)).mean()


@pytest.mark.parametrize("smoothing", [0.0, 0.2])
def test_bce_matches_a_float64_formula(smoothing):
    torch.manual_seed(0)
    disc = small_disc()
    expert, policy = samples(20, shift=0.5), samples(20)
    out = DiscriminatorLoss(disc, label_smoothing=smoothing)(sides(expert, policy))
    with torch.no_grad():
        le, lp = disc(expert.clone())["d_logit"], disc(policy.clone())["d_logit"]
    ref = 0.5 * (_bce64(le, 1 - smoothing / 2) + _bce64(lp, smoothing / 2))
    torch.testing.assert_close(out["bce"].double(), ref, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(out["loss_discriminator"].detach(), out["bce"])
    assert out["gradient_penalty"].item() == 0.0
    torch.testing.assert_close(out["expert_accuracy"], (le > 0).float().mean())
    torch.testing.assert_close(out["policy_accuracy"], (lp < 0).float().mean())
    torch.testing.assert_close(out["d_expert"], torch.sigmoid(le).mean())
    torch.testing.assert_close(out["d_policy"], torch.sigmoid(lp).mean())


def test_gradient_penalty_matches_autograd_by_hand():
    torch.manual_seed(0)
    disc = small_disc(hidden=(16, 16))
    loss = DiscriminatorLoss(disc, gradient_penalty=7.0)
    expert, policy, alpha = samples(12, shift=1.0), samples(12), torch.rand(12)
    term, mean_norm = loss.penalty(expert, policy, alpha)

    a = alpha[:, None]
    obs = (a * expert["observation"] + (1 - a) * policy["observation"]).requires_grad_(True)
    act = (a * expert["action"] + (1 - a) * policy["action"]).requires_grad_(True)
    grad_obs, grad_act = torch.autograd.grad(disc.module(obs, act).sum(), [obs, act])
    norm = (grad_obs.pow(2).sum(-1) + grad_act.pow(2).sum(-1)).sqrt()
    torch.testing.assert_close(term, 7.0 * (norm - 1).pow(2).mean())
    torch.testing.assert_close(mean_norm, norm.mean())
    term.backward()  # differentiable w.r.t. the discriminator (double backward)
    weights = [m.weight for m in disc.module.modules() if isinstance(m, nn.Linear)]
    assert all(w.grad is not None and w.grad.abs().sum() > 0 for w in weights)


def test_interpolation_is_per_sample_and_the_total_adds_up():
    disc = recording_disc()
    torch.manual_seed(0)
    out = DiscriminatorLoss(disc, gradient_penalty=2.0)(sides(samples(30, shift=2.0), samples(30)))
    (obs, act), (mix_obs, mix_act) = disc.module.calls
    e = torch.cat([obs[:30], act[:30]], -1)
    p = torch.cat([obs[30:], act[30:]], -1)
    mix = torch.cat([mix_obs, mix_act], -1)
    differs = (e - p).abs() > 1e-3
    ratio = torch.where(differs, (mix - p) / torch.where(differs, e - p, 1.0), float("nan"))
    lo, hi = ratio.nan_to_num(float("inf")).min(-1).values, ratio.nan_to_num(-float("inf")).max(-1).values
    torch.testing.assert_close(lo, hi, rtol=0, atol=1e-4)  # one weight for all of a sample's inputs
    assert ((lo >= 0) & (lo <= 1)).all() and lo.std() > 0.1  # drawn per sample from U(0, 1)
    torch.testing.assert_close(out["loss_discriminator"].detach(), out["bce"] + out["gradient_penalty"])


def test_batches_are_balanced_random_draws_not_the_first_frames():
    disc = recording_disc(n_obs=1)
    expert = TensorDict(observation=torch.arange(1000.0)[:, None], action=torch.eye(2)[[0] * 1000],
                        batch_size=[1000])
    policy = TensorDict(observation=-1 - torch.arange(30.0)[:, None], action=torch.eye(2)[[1] * 30],
                        batch_size=[30])
    torch.manual_seed(0)
    DiscriminatorLoss(disc, batch_size=50)(sides(expert, policy))
    (obs, _), = disc.module.calls
    drawn_e, drawn_p = obs[:50, 0], obs[50:, 0]
    assert len(obs) == 100  # 50 a side
    assert (drawn_e >= 0).all() and (drawn_p < 0).all()
    assert drawn_e.unique().numel() == 50 and drawn_e.max() > 500  # without replacement, across the batch
    assert not torch.equal(drawn_e.sort().values, torch.arange(50.0))
    assert drawn_p.unique().numel() <= 30  # the smaller side is drawn with replacement
    disc.module.calls.clear()
    DiscriminatorLoss(disc)(sides(expert, policy))  # default: the smaller side's size
    assert len(disc.module.calls[0][0]) == 60


@pytest.mark.parametrize("expert_batch, policy_batch", [((6, 5), (40,)), ((), (3,)), ((2, 3, 4), (2, 12))])
def test_sides_of_any_batch_shape(expert_batch, policy_batch):
    disc = small_disc(obs_shape=(T, D), n_actions=A)

    def batch(shape):
        action = F.one_hot(torch.randint(A, shape), A).float()
        return TensorDict(observation=torch.randn(*shape, T, D), action=action, batch_size=shape)

    out = DiscriminatorLoss(disc, gradient_penalty=1.0)(sides(batch(expert_batch), batch(policy_batch)))
    assert out.batch_size == () and torch.isfinite(out["loss_discriminator"])
    out["loss_discriminator"].backward()


def test_absorbing_samples_follow_terminations():
    disc = recording_disc(absorbing=True)
    expert, policy = samples(10), samples(10)
    expert["next", "terminated"] = torch.zeros(10, 1, dtype=torch.bool)
    policy["next", "terminated"] = torch.zeros(10, 1, dtype=torch.bool)
    expert["next", "terminated"][[2, 5, 9]] = True
    policy["next", "terminated"][4] = True
    DiscriminatorLoss(disc)(sides(expert, policy))
    obs, act, flag = disc.module.calls[0]
    assert flag.shape == (10 + 3 + 10 + 1, 1)
    assert flag[:10].sum() == 0 and (flag[10:13] == 1).all() and flag[13:23].sum() == 0 and flag[23] == 1
    assert obs[10:13].abs().sum() == 0 and act[10:13].abs().sum() == 0
    with pytest.raises(KeyError, match=r"no entry \('next', 'terminated'\)"):
        DiscriminatorLoss(disc)(sides(samples(4), samples(4)))


def test_absorbing_mode_takes_the_env_int64_one_hot_actions():
    obs_spec = Composite(observation=Unbounded((16, 12)))
    disc = make_discriminator(obs_spec, OneHot(4), absorbing=True)

    def side(n):
        td = TensorDict(observation=torch.randn(n, 16, 12),
                        action=F.one_hot(torch.randint(4, (n,)), 4), batch_size=[n])  # int64
        td["next", "terminated"] = torch.zeros(n, 1, dtype=torch.bool)
        td["next", "terminated"][-1] = True
        return td

    out = DiscriminatorLoss(disc)(sides(side(8), side(8)))
    assert torch.isfinite(out["loss_discriminator"])


# --- DiscriminatorLoss: what it learns ------------------------------------------------

def _clouds(n, generator):
    mean = torch.tensor([2.0, 2.0])
    action = torch.eye(2)[[0] * n]
    expert = TensorDict(observation=torch.randn(n, 2, generator=generator) + mean, action=action,
                        batch_size=[n])
    policy = TensorDict(observation=torch.randn(n, 2, generator=generator) - mean, action=action.clone(),
                        batch_size=[n])
    return expert, policy


def _train_on_clouds(gradient_penalty):
    torch.manual_seed(0)
    generator = torch.Generator().manual_seed(1)
    disc = small_disc(obs_shape=(2,), hidden=(32, 32))
    loss = DiscriminatorLoss(disc, batch_size=128, gradient_penalty=gradient_penalty)
    opt = torch.optim.Adam(loss.parameters(), lr=3e-3)
    expert, policy = _clouds(2000, generator)
    for _ in range(300):
        opt.zero_grad()
        loss(sides(expert, policy))["loss_discriminator"].backward()
        opt.step()
    expert, policy = _clouds(1000, generator)  # held out
    with torch.no_grad():
        right_e = (disc(expert)["d_logit"] > 0).float().mean()
        right_p = (disc(policy)["d_logit"] < 0).float().mean()
    accuracy = 0.5 * (right_e + right_p)
    alpha = torch.rand(1000, 1, generator=generator)
    mixed = (alpha * expert["observation"] + (1 - alpha) * policy["observation"]).requires_grad_(True)
    grad, = torch.autograd.grad(disc.module(mixed, expert["action"]).sum(), mixed)
    return accuracy.item(), grad.norm(dim=-1).mean().item()


def test_separates_two_gaussian_clouds_and_the_penalty_keeps_unit_gradients():
    accuracy, norm_free = _train_on_clouds(0.0)
    accuracy_gp, norm_gp = _train_on_clouds(10.0)
    assert accuracy > 0.95 and accuracy_gp > 0.95
    assert 0.7 < norm_gp < 1.3  # ||grad D|| near 1 on fresh interpolates
    assert abs(norm_free - 1) > abs(norm_gp - 1)  # unpenalised gradients drift away from 1


# --- DiscriminatorLoss: bad input -----------------------------------------------------

def test_discriminator_loss_bad_input_names_the_key():
    loss = DiscriminatorLoss(small_disc())
    with pytest.raises(KeyError, match="no 'policy' sub-tensordict"):
        loss(TensorDict(expert=samples(4)))
    with pytest.raises(KeyError, match=r"the policy batch has no entry 'action'"):
        loss(sides(samples(4), samples(4).exclude("action")))
    with pytest.raises(ValueError, match=r"'observation' has per-sample shape \[3\] in the expert batch and "
                                         r"\[5\]"):
        loss(sides(samples(4), samples(4, obs_shape=(5,))))
    with pytest.raises(ValueError, match=r"'action' has shape \[8\] and dtype torch.int64: expected a float "
                                         r"one-hot \[\*B, 2\]"):
        index = torch.zeros(4, dtype=torch.long)  # Categorical-spec actions on both sides
        loss(sides(samples(4).set("action", index), samples(4).set("action", index)))
    nan = samples(4)
    nan["observation"][2, 1] = float("nan")
    with pytest.raises(ValueError, match=r"'observation' in the expert batch holds NaN or inf values: "
                                         r"expected finite floats of shape \[N, 3\]"):
        loss(sides(nan, samples(4)))
    with pytest.raises(ValueError, match="gradient_penalty=-1"):
        DiscriminatorLoss(small_disc(), gradient_penalty=-1)
    loss.set_keys(expert="demo")
    with pytest.raises(KeyError, match="no 'demo' sub-tensordict"):
        loss(sides(samples(4), samples(4)))
    out = loss(TensorDict(demo=samples(4), policy=samples(4)))
    assert torch.isfinite(out["loss_discriminator"])


def test_discriminator_loss_rechecks_data_modified_in_place():
    # data found finite is not checked again on the next iteration, unless it changed
    loss = DiscriminatorLoss(small_disc())
    expert, policy = samples(8), samples(8)
    loss(sides(expert, policy))
    loss(sides(expert, policy))
    expert["observation"][5, 0] = float("inf")
    with pytest.raises(ValueError, match="'observation' in the expert batch holds NaN or inf values"):
        loss(sides(expert, policy))


# --- reward ---------------------------------------------------------------------------

def test_reward_forms_match_float64_formulas_and_stay_finite():
    logit = torch.tensor([-60.0, -3.0, -0.5, 0.0, 1.5, 60.0])
    d = torch.sigmoid(logit.double())
    one_minus_d = torch.sigmoid(-logit.double())  # 1 - D without cancellation
    refs = {"gail": -torch.log(one_minus_d), "log_d": torch.log(d),
            "airl": torch.log(d) - torch.log(one_minus_d)}
    for form in REWARD_FORMS:
        got = reward_from_logit(logit, form)
        assert torch.isfinite(got).all()
        torch.testing.assert_close(got.double(), refs[form], rtol=1e-6, atol=1e-6)
    assert (reward_from_logit(logit, "gail") > 0).all() and (reward_from_logit(logit, "log_d") < 0).all()
    with pytest.raises(ValueError, match="form='wgan' is invalid"):
        reward_from_logit(logit, "wgan")


@pytest.mark.parametrize("form", REWARD_FORMS)
def test_reward_module_writes_reward_and_keeps_the_task_reward(form):
    torch.manual_seed(0)
    disc = small_disc()
    rollout = samples(12).reshape(3, 4)
    rollout["next", "reward"] = torch.randn(3, 4, 1)
    task = rollout["next", "reward"].clone()
    reward = DiscriminatorReward(disc, form=form)
    rollout = reward(rollout)
    with torch.no_grad():
        expected = reward_from_logit(disc(rollout.select("observation", "action"))["d_logit"], form)
    torch.testing.assert_close(rollout["next", "reward"], expected)
    torch.testing.assert_close(rollout["next", "task_reward"], task)
    assert not rollout["next", "reward"].requires_grad
    reward(rollout)  # relabelling again keeps the task reward
    torch.testing.assert_close(rollout["next", "task_reward"], task)


def test_absorbing_reward_adds_the_discounted_absorbing_value():
    torch.manual_seed(0)
    disc = small_disc(absorbing=True)
    rollout = samples(8)
    rollout["next", "reward"] = torch.zeros(8, 1)
    rollout["next", "terminated"] = torch.zeros(8, 1, dtype=torch.bool)
    rollout["next", "terminated"][7] = True
    out = DiscriminatorReward(disc, form="airl", absorbing=True, gamma=0.9)(rollout.clone())
    with torch.no_grad():
        base = disc.module(rollout["observation"], rollout["action"], torch.zeros(8, 1))
        r_abs = disc.module(torch.zeros(1, 3), torch.zeros(1, 2), torch.ones(1, 1))
    expected = base + rollout["next", "terminated"].float() * 0.9 / 0.1 * r_abs
    torch.testing.assert_close(out["next", "reward"], expected)
    plain = DiscriminatorReward(disc, form="airl", absorbing=False)(rollout.clone())
    torch.testing.assert_close(plain["next", "reward"], base)
    with pytest.raises(ValueError, match="absorbing=True needs a discriminator that reads 'absorbing'"):
        DiscriminatorReward(small_disc(), absorbing=True)


# --- GAIL -----------------------------------------------------------------------------

def _fake_rollout(actor, n_envs=2, steps=8):
    spec = window_spec()
    with torch.no_grad():
        td = actor(spec.rand((n_envs, steps)))
    nxt = spec.rand((n_envs, steps))
    nxt.update(reward=torch.randn(n_envs, steps, 1), done=torch.zeros(n_envs, steps, 1, dtype=torch.bool),
               terminated=torch.zeros(n_envs, steps, 1, dtype=torch.bool))
    td["next"] = nxt
    return td


def test_gail_exposes_two_disjoint_loss_groups():
    torch.manual_seed(0)
    spec = window_spec()
    actor, critic = make_conv_actor(spec, OneHot(A)), make_value_operator(spec, OneHot(A))
    disc = make_discriminator(spec, OneHot(A))
    gail = GAIL(actor, critic, disc, gradient_penalty=1.0, reward_form="gail")
    gen = {id(p) for p in gail.generator_parameters()}
    dis = {id(p) for p in gail.discriminator_parameters()}
    assert gen == {id(p) for p in list(actor.parameters()) + list(critic.parameters())}
    assert dis == {id(p) for p in disc.parameters()}
    assert not gen & dis

    opt_d = torch.optim.Adam(gail.discriminator_parameters(), lr=1e-2)
    opt_g = torch.optim.Adam(gail.generator_parameters(), lr=1e-3)
    rollout, expert = _fake_rollout(actor), _fake_rollout(actor)
    actor_before = [p.detach().clone() for p in actor.parameters()]
    disc_before = [p.detach().clone() for p in disc.parameters()]
    opt_d.zero_grad()
    gail.discriminator_loss(expert, rollout)["loss_discriminator"].backward()
    opt_d.step()
    assert all(torch.equal(a, b) for a, b in zip(actor_before, actor.parameters()))
    assert not all(torch.equal(a, b) for a, b in zip(disc_before, disc.parameters()))

    task = rollout["next", "reward"].clone()
    rollout = gail.relabel(rollout)
    with torch.no_grad():  # the reward uses the discriminator just trained
        expected = F.softplus(disc(rollout.select("observation", "action"))["d_logit"])
    torch.testing.assert_close(rollout["next", "reward"], expected)
    torch.testing.assert_close(rollout["next", "task_reward"], task)
    assert rollout["advantage"].shape == (2, 8, 1) and rollout["value_target"].shape == (2, 8, 1)

    disc_before = [p.detach().clone() for p in disc.parameters()]
    out = gail.generator_loss(rollout.reshape(-1))
    assert set(GAIL.GENERATOR_LOSSES) <= set(out.keys())
    opt_g.zero_grad()
    out["loss_generator"].backward()
    opt_g.step()
    assert not all(torch.equal(a, b) for a, b in zip(actor_before, actor.parameters()))
    assert all(torch.equal(a, b) for a, b in zip(disc_before, disc.parameters()))


# --- BC -------------------------------------------------------------------------------

@pytest.mark.parametrize("label", ["one_hot_int64", "one_hot_bool", "one_hot_float", "index", "index_1"])
@pytest.mark.parametrize("batch", [(6,), (2, 5)])
def test_bc_loss_matches_cross_entropy_in_float64(label, batch):
    torch.manual_seed(0)
    actor = make_conv_actor(window_spec(), OneHot(A))
    nn.init.normal_(actor.module[0].module.head[-1].weight)
    data = window_spec().rand(batch)
    index = torch.randint(A, batch)
    labels = {"one_hot_int64": F.one_hot(index, A), "one_hot_bool": F.one_hot(index, A).bool(),
              "one_hot_float": F.one_hot(index, A).float(), "index": index,
              "index_1": index[..., None]}[label]
    out = DiscreteBCLoss(actor, label_smoothing=0.1)(data.clone().set("action", labels))
    with torch.no_grad():
        logits = actor.module[0](data.clone())["logits"].double()
    log_p = torch.log_softmax(logits, -1)
    ref = -(0.9 * log_p.gather(-1, index[..., None]).squeeze(-1) + 0.1 * log_p.mean(-1)).mean()
    torch.testing.assert_close(out["loss_bc"].double(), ref, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(out["accuracy"], (logits.argmax(-1) == index).float().mean())


def test_torchrl_bc_loss_on_this_discrete_actor():
    """Why DiscreteBCLoss exists: torchrl 0.15's BCLoss agrees with it on float one-hot labels
    but fails on the int64 one-hots this task's env and expert produce."""
    from torchrl.objectives import BCLoss

    torch.manual_seed(0)
    actor = make_conv_actor(window_spec(), OneHot(A, dtype=torch.int64))
    data = window_spec().rand((8,)).set("action", F.one_hot(torch.randint(A, (8,)), A))
    ours = DiscreteBCLoss(actor)(data.clone())["loss_bc"]
    theirs = BCLoss(actor)(data.clone().set("action", data["action"].float()))["loss_bc"]
    torch.testing.assert_close(theirs, ours)
    with pytest.raises(RuntimeError, match="Expected floating point type for target"):
        BCLoss(actor)(data.clone())


def test_bc_bad_labels_name_the_key():
    loss = DiscreteBCLoss(make_conv_actor(window_spec(), OneHot(A)))
    data = window_spec().rand((3,))
    with pytest.raises(ValueError, match=r"'action' has shape \[3, 4\] but is not a one-hot"):
        loss(data.clone().set("action", torch.full((3, 4), 1)))
    with pytest.raises(ValueError, match=r"'action' holds indices outside \[0, 4\)"):
        loss(data.clone().set("action", torch.tensor([0, 4, 1])))
    with pytest.raises(TypeError, match=r"'action' has dtype torch.float32 and shape \[3\]"):
        loss(data.clone().set("action", torch.tensor([0.0, 1.0, 2.0])))
    with pytest.raises(KeyError, match="no expert label 'action'"):
        loss(data.clone())


def test_bc_reproduces_the_scripted_expert_on_held_out_episodes():
    """Record the first 4 s of 8 scripted-expert episodes at the paper's 6 µm (where it
    stalls and wiggles, so the labels use actions 0, 1 and 2), hold out 2 episodes in which
    the label changes, train on the other 6."""
    from peg_torchrl.envs import ScriptedExpert, make_env

    env = make_env(seed=2, num_envs=8, time_limit_s=4.0)
    with torch.no_grad():
        demos = env.rollout(400, ScriptedExpert(seed=0).as_module(), break_when_any_done=False)
    labels = demos["action"].argmax(-1)
    varied = [i for i in range(8) if labels[i].unique().numel() > 1]
    assert len(varied) >= 3 and len(labels.unique()) >= 3
    held = varied[-2:]
    train = demos[[i for i in range(8) if i not in held]].reshape(-1)
    held_out = demos[held].reshape(-1)
    torch.manual_seed(0)
    actor = make_conv_actor(env.observation_spec, env.action_spec)
    loss = DiscreteBCLoss(actor)
    opt = torch.optim.Adam(loss.parameters(), lr=1e-3, weight_decay=1e-4)
    for _ in range(200):
        out = loss(train[torch.randint(train.shape[0], (256,))])
        opt.zero_grad()
        out["loss_bc"].backward()
        opt.step()
    with torch.no_grad():
        accuracy = loss(held_out)["accuracy"].item()
    majority = labels[held].flatten().bincount().max().item() / labels[held].numel()
    repeat = (held_out["action_history"][:, -1].argmax(-1) == labels[held].flatten()).float().mean().item()
    print(f"held-out BC accuracy {accuracy:.3f} (majority label {majority:.3f}, "
          f"repeat the previous action {repeat:.3f})")
    assert accuracy >= 0.9 and accuracy > majority + 0.05
    # The actor acts in the env it was trained for.
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        assert env.rollout(5, actor)["action"].shape == (8, 5, A)


# --- reuse: a plain TorchRL PPO loop on another env -------------------------------------

def test_reuse_in_a_plain_ppo_loop_on_cartpole():
    """Our transforms, policy, critic, discriminator, DiscriminatorLoss and reward in a
    TorchRL Collector + GAE + ClipPPOLoss loop on dm_control's cartpole with 4 discretised
    actions: GAIL imitates an expert that always pushes right (action 3)."""
    from torchrl.collectors import Collector
    from torchrl.envs import (
        ActionDiscretizer,
        Compose,
        DMControlEnv,
        DoubleToFloat,
        InitTracker,
        StepCounter,
        TransformedEnv,
    )
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.value import GAE

    from peg_torchrl.envs.transforms import action_history, windowed_layer_norm

    torch.manual_seed(0)
    env = TransformedEnv(DMControlEnv("cartpole", "balance"), Compose(
        ActionDiscretizer(num_intervals=4, categorical=False), InitTracker(), StepCounter(max_steps=100),
        action_history(2),  # before DoubleToFloat, as on the peg env
        DoubleToFloat(),
        windowed_layer_norm(("position", "velocity"), "observation", window=8),
    ))
    env.set_seed(0)
    actor = make_conv_actor(env.observation_spec, env.action_spec, channels=[8], kernel_size=3, hidden=[32])
    critic = make_value_operator(env.observation_spec, env.action_spec, hidden=[32])
    disc = make_discriminator(env.observation_spec, env.action_spec, hidden=[32])
    assert actor.module[0].module.window == 8 and actor.module[0].module.n_features == 5

    push_right = TensorDictModule(lambda pos: F.one_hot(torch.full(pos.shape[:-1], 3), 4).bool(),
                                  in_keys=["position"], out_keys=["action"])
    expert = env.rollout(200, push_right, break_when_any_done=False).select("observation", "action")
    expert["action"] = expert["action"].float()  # the discriminator takes float one-hots

    disc_loss = DiscriminatorLoss(disc, gradient_penalty=1.0)
    reward = DiscriminatorReward(disc, form="airl")
    ppo = ClipPPOLoss(actor, critic, entropy_coeff=0.0, normalize_advantage=True)
    gae = GAE(gamma=0.95, lmbda=0.95, value_network=critic)
    opt_g = torch.optim.Adam(ppo.parameters(), lr=3e-3)
    opt_d = torch.optim.Adam(disc_loss.parameters(), lr=1e-3)
    collector = Collector(env, actor, frames_per_batch=200, total_frames=200 * 8)
    p_expert, expert_accuracy = [], []
    for batch in collector:
        p_expert.append(torch.softmax(batch["logits"], -1)[..., 3].mean().item())
        assert batch["action"].dtype == torch.bool  # the env's spec dtype
        policy = batch.select("observation", "action")
        policy["action"] = policy["action"].float()
        for _ in range(20):
            out = disc_loss(sides(expert, policy))
            opt_d.zero_grad()
            out["loss_discriminator"].backward()
            opt_d.step()
        expert_accuracy.append(out["expert_accuracy"].item())
        env_reward = batch["next", "reward"].clone()
        with torch.no_grad():
            gae(reward(batch))
        torch.testing.assert_close(batch["next", "task_reward"], env_reward)
        flat = batch.reshape(-1)
        for _ in range(4):
            for index in torch.randperm(flat.shape[0]).split(50):
                losses = ppo(flat[index])
                opt_g.zero_grad()
                (losses["loss_objective"] + losses["loss_critic"]).backward()
                opt_g.step()
    collector.shutdown()
    print("P(expert action) per batch", [round(p, 2) for p in p_expert])
    assert p_expert[0] < 0.35  # uniform-ish start
    assert p_expert[-1] > 0.5
    assert max(expert_accuracy) > 0.9


# --- Hydra ----------------------------------------------------------------------------

def test_hydra_configs_build_the_losses():
    from peg_torchrl.objectives import (
        BCLossConfig,
        DiscriminatorLossConfig,
        DiscriminatorRewardConfig,
        GAILLossConfig,
        PPOLossConfig,
    )

    spec = window_spec()
    actor, critic = make_conv_actor(spec, OneHot(A)), make_value_operator(spec, OneHot(A))
    disc = make_discriminator(spec, OneHot(A))
    loss = instantiate(DiscriminatorLossConfig(batch_size=16, gradient_penalty=5.0))(disc)
    assert isinstance(loss, DiscriminatorLoss) and loss.batch_size == 16 and loss.gradient_penalty == 5.0
    reward = instantiate(DiscriminatorRewardConfig(form="log_d", gamma=0.9))(disc)
    assert isinstance(reward, DiscriminatorReward) and reward.form == "log_d" and reward.gamma == 0.9
    gail = instantiate(GAILLossConfig(reward_form="gail", clip_epsilon=0.1))(actor, critic, disc)
    assert isinstance(gail, GAIL) and gail.reward.form == "gail"
    assert gail.generator.clip_epsilon.item() == pytest.approx(0.1)
    bc = instantiate(BCLossConfig(label_smoothing=0.05))(actor)
    assert isinstance(bc, DiscreteBCLoss) and bc.label_smoothing == 0.05
    ppo = instantiate(PPOLossConfig(lmbda=0.9))(actor, critic)
    assert ppo.advantage.lmbda.item() == pytest.approx(0.9)
    # one default per parameter: the configs' defaults are the signatures'
    assert GAILLossConfig().lmbda == inspect.signature(GAIL).parameters["lmbda"].default == 0.5
    assert DiscriminatorLossConfig().batch_size is None
