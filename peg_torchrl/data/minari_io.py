"""Export to and import from Minari's HDF5 layout (``pip install 'peg-torchrl[minari]'``).

Exported, a dataset is a Minari dataset that ``minari.load_dataset`` and TorchRL's
``MinariExperienceReplay(..., load_from_local_minari=True)`` open: per episode
``observations`` (a dict of the raw observation fields, T + 1 rows), ``actions`` (the
label as a ``Discrete(4)`` index), ``rewards``, ``terminations``, ``truncations`` and
``infos["command"]`` (the raw command; row t + 1 is the command of step t, as Gymnasium
returns infos from ``step``; row 0 is zeros). Our ``meta.json`` travels beside it as
``peg_torchrl_meta.json`` so an import restores clearance, units, source and seeds.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import warnings
from pathlib import Path
from typing import Optional

import numpy as np
import torch
from tensordict import TensorDict

from peg_torchrl.data.layout import FIELDS, OBSERVATION_FIELDS
from peg_torchrl.data.load import read_demos
from peg_torchrl.data.store import DemoDataError, DemoStore

SIDE_META = "peg_torchrl_meta.json"
_ENV_VAR = "MINARI_DATASETS_PATH"


def _minari():
    try:
        import gymnasium
        import minari
        from minari.data_collector import EpisodeBuffer
    except ImportError as e:
        raise RuntimeError(f"Minari export/import needs minari with HDF5 and pillow ({e}): "
                           "pip install 'peg-torchrl[minari]'") from None
    return minari, gymnasium, EpisodeBuffer


@contextlib.contextmanager
def _datasets_path(root: Optional[os.PathLike]):
    """Point Minari at ``root`` (``MINARI_DATASETS_PATH``) for the duration of the block."""
    if root is None:
        yield
        return
    previous = os.environ.get(_ENV_VAR)
    os.environ[_ENV_VAR] = str(Path(root).resolve())
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop(_ENV_VAR, None)
        else:
            os.environ[_ENV_VAR] = previous


def _spaces(gym):
    observation = gym.spaces.Dict({
        key: gym.spaces.Box(-np.inf, np.inf, shape, np.float32)
        for key, (shape, _) in OBSERVATION_FIELDS.items()
    })
    return observation, gym.spaces.Discrete(4)


def _description(meta: dict) -> str:
    units = meta["units"]
    return (f"Peg-in-hole demonstrations ({meta['source']}, clearance {meta['clearance_um']:g} µm, "
            f"{meta['control_rate_hz']:g} Hz), exported from peg-torchrl. Observations: "
            + "; ".join(f"{k}: {units[k]}" for k in OBSERVATION_FIELDS)
            + f". Actions: {units['action']}. infos.command: {units['command']}.")


def export_minari(path, dataset_id: str, *, root: Optional[os.PathLike] = None, overwrite: bool = False,
                  author: Optional[str] = None) -> Path:
    """Write the dataset at ``path`` as the Minari dataset ``dataset_id`` (e.g.
    ``"peg-torchrl/scripted-6um-v0"``) under ``root`` (default: ``MINARI_DATASETS_PATH``
    or ``~/.minari/datasets``). Returns the Minari dataset directory."""
    minari, gym, EpisodeBuffer = _minari()
    demos = read_demos(path)
    buffers = []
    for i, ep in enumerate(demos.meta["episodes"]):
        steps = demos.episode(i)
        observations = {
            key: torch.cat([steps.get(key), steps.get(("next", key))[-1:]]).numpy()
            for key in OBSERVATION_FIELDS
        }
        command = steps.get("command").numpy()
        infos = {"command": np.concatenate([np.zeros((1, 6), np.float32), command])}
        buffers.append(EpisodeBuffer(
            id=i, seed=ep.get("seed"), observations=observations,
            actions=steps.get("action").argmax(-1).numpy(),
            rewards=steps.get(("next", "reward")).reshape(-1).numpy(),
            terminations=steps.get(("next", "terminated")).reshape(-1).numpy(),
            truncations=steps.get(("next", "truncated")).reshape(-1).numpy(),
            infos=infos,
        ))
    observation_space, action_space = _spaces(gym)
    meta = demos.meta
    with _datasets_path(root):
        from minari.storage import get_dataset_path

        target = Path(get_dataset_path(dataset_id))
        if target.exists():
            if not overwrite:
                raise FileExistsError(f"{target}: Minari dataset {dataset_id!r} exists; pass overwrite=True")
            shutil.rmtree(target)
        with warnings.catch_warnings():  # Minari warns about every optional field left empty
            warnings.simplefilter("ignore", UserWarning)
            minari.create_dataset_from_buffers(
                dataset_id, buffers, observation_space=observation_space, action_space=action_space,
                algorithm_name=f"peg-torchrl {meta['source']}", author=author, data_format="hdf5",
                description=_description(meta),
            )
    (target / SIDE_META).write_text(json.dumps(meta, indent=2, ensure_ascii=False), encoding="utf-8")
    return target


def import_minari(dataset_id: str, path, *, root: Optional[os.PathLike] = None,
                  clearance_um: Optional[float] = None, source: Optional[str] = None,
                  control_timestep_s: Optional[float] = None) -> DemoStore:
    """Import the Minari dataset ``dataset_id`` into a new dataset at ``path``.

    Metadata come from the ``peg_torchrl_meta.json`` that :func:`export_minari` writes;
    for other Minari datasets of this task pass ``clearance_um`` and ``source`` (and
    ``control_timestep_s`` if not 0.01 s). Observations must hold the raw fields
    (``pose``, ``wrench``, ...), actions a ``Discrete(4)`` index.
    """
    minari, _, _ = _minari()
    with _datasets_path(root):
        from minari.storage import get_dataset_path

        folder = Path(get_dataset_path(dataset_id))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            dataset = minari.load_dataset(dataset_id)
        episodes = list(dataset.iterate_episodes())
    side = folder / SIDE_META
    meta = json.loads(side.read_text(encoding="utf-8")) if side.is_file() else {}
    clearance_um = clearance_um if clearance_um is not None else meta.get("clearance_um")
    source = source if source is not None else meta.get("source")
    if control_timestep_s is None:
        control_timestep_s = meta.get("control_timestep_s", 0.01)
    if clearance_um is None or source is None:
        raise ValueError(f"{folder}: no {SIDE_META} (not exported by peg-torchrl): "
                         "pass clearance_um and source")
    store = DemoStore.create(path, clearance_um=clearance_um, source=source,
                             control_timestep_s=control_timestep_s, task=meta.get("task"),
                             recorder=meta.get("recorder"), seed=meta.get("seed"), exist_ok=False)
    records = meta.get("episodes", [])
    for i, ep in enumerate(episodes):
        steps = _episode_steps(ep, folder)
        extra = dict(records[i]) if i < len(records) else {}
        seed = extra.get("seed")
        for key in ("index", "start", "length", "seed", "success", "insertion_time_s", "recorded_utc"):
            extra.pop(key, None)
        store.append(steps, seed=seed, info={**extra, "imported_from": f"minari:{dataset_id}"})
    return store


def _episode_steps(ep, folder: Path) -> TensorDict:
    """A Minari ``EpisodeData`` in the dataset layout."""
    obs = ep.observations
    if not isinstance(obs, dict):
        raise DemoDataError(folder, "observations", "not a dict of fields, expected the raw fields "
                            f"{list(OBSERVATION_FIELDS)}")
    n = len(ep.actions)
    td = {}
    for key, (shape, dtype) in OBSERVATION_FIELDS.items():
        if key not in obs:
            raise DemoDataError(folder, f"observations.{key}", f"missing, expected {list(shape)} per step")
        value = torch.as_tensor(np.asarray(obs[key]), dtype=dtype).reshape(n + 1, *shape)
        td[key], td[("next", key)] = value[:-1], value[1:]
    actions = np.asarray(ep.actions)
    if actions.shape != (n,) or not np.isin(actions, np.arange(4)).all():
        raise DemoDataError(folder, "actions", f"shape {list(actions.shape)} with values "
                            f"{sorted(set(actions.reshape(-1).tolist()))[:8]}, expected [T] indices in 0..3")
    td["action"] = torch.nn.functional.one_hot(torch.as_tensor(actions, dtype=torch.int64), 4)
    infos = ep.infos or {}
    if "command" in infos:
        command = np.asarray(infos["command"], dtype=np.float32).reshape(-1, 6)
        command = command[1:] if len(command) == n + 1 else command
    else:
        command = td[("next", "commanded_wrench")].numpy()
    td["command"] = torch.as_tensor(command, dtype=torch.float32).reshape(n, 6)
    td[("next", "reward")] = torch.as_tensor(np.asarray(ep.rewards), dtype=torch.float32).reshape(n, 1)
    term = torch.as_tensor(np.asarray(ep.terminations), dtype=torch.bool).reshape(n, 1)
    trunc = torch.as_tensor(np.asarray(ep.truncations), dtype=torch.bool).reshape(n, 1)
    td[("next", "terminated")], td[("next", "truncated")], td[("next", "done")] = term, trunc, term | trunc
    false = torch.zeros(n, 1, dtype=torch.bool)
    td["done"], td["terminated"], td["truncated"] = false, false.clone(), false.clone()
    is_init = false.clone()
    is_init[0] = True
    td["is_init"] = is_init
    td["episode"] = torch.zeros(n, dtype=torch.int64)
    out = TensorDict(batch_size=[n])
    for key in FIELDS:
        out.set(key, td[key])
    return out
