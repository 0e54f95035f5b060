"""``ValueNet``: the state-value critic for PPO over the same inputs as the policy."""

from __future__ import annotations

from peg_torchrl.modules.policy import WindowHead


class ValueNet(WindowHead):
    """State value ``V(s)`` from the flattened window and the action history.

    Args:
        observation_shape: trailing shape of ``observation`` (``(T, D)``, or ``(D,)``).
        n_actions: A, the one-hot width of ``action_history``.
        history: H, previous actions fed back (0: none).
        hidden: widths of the dense layers.
        activation: a name (``"tanh"``, ``"relu"``, ...) or an ``nn.Module`` class.

    Inputs ``observation [*B, *observation_shape]``, ``action_history [*B, H, A]``;
    output ``[*B, 1]``.

    Example:
        >>> import torch
        >>> critic = ValueNet(observation_shape=(16, 12), n_actions=4, history=4)
        >>> critic(torch.randn(5, 16, 12), torch.zeros(5, 4, 4)).shape
        torch.Size([5, 1])
    """

    n_outputs = 1
