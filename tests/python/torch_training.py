"""What the PyTorch interop tests share (not a test file): the policy metadata of the conftest
data and a few DDPM training steps of a torch network on it. Imported only by tests that have
already skipped themselves when torch is missing."""

import torch

import dse.torch_modules as tm


def policy_metadata(normalizer, basis, schedule, horizon=32, dof=7):
    """The PolicyMetadata of a policy over the conftest's normaliser, basis and schedule."""
    s = basis.standardization
    return tm.PolicyMetadata(horizon=horizon, dof=dof, betas=schedule.betas, normalizer_kind=normalizer.kind,
                             normalizer_shift=normalizer.shift, normalizer_scale=normalizer.scale,
                             basis_kind=basis.kind, basis_synthesis=basis.synthesis, standardization_kind=s.kind,
                             standardization_shift=s.shift, standardization_scale=s.scale)


def ddpm_train(model, actions, observations, schedule, steps, lr, batch=32):
    """`steps` Adam steps of the DDPM epsilon loss on float32 (actions, observations) tensors, with
    minibatches, steps and noise from torch's global generator (seed it first); eval mode after."""
    optimiser = torch.optim.Adam(model.parameters(), lr=lr)
    alpha_bars = torch.from_numpy(schedule.alpha_bars)
    for _ in range(steps):
        t = torch.randint(0, schedule.num_train_steps, (batch,))
        idx = torch.randint(0, actions.shape[0], (batch,))
        eps = torch.randn(batch, actions.shape[1])
        ab = alpha_bars[t].float()[:, None]
        loss = torch.nn.functional.mse_loss(model(ab.sqrt() * actions[idx] + (1 - ab).sqrt() * eps, t,
                                                  observations[idx]), eps)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    return model.eval()
