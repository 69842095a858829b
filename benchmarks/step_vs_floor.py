"""How close is a training step to the cost of its optimisation step? The floor, our update, train.py's step.

    python benchmarks/step_vs_floor.py [--device cpu|cuda] [--steps 15000] [--threads 1] \
        [--setting issue|cpu_pointmaze_solve|paper_pointmaze|paper_fetch_stack2] [--cpu-preset] \
        [--before OLD_CHECKOUT] [--rounds 3] [--compile] [--orders] [--updates-only]

In one process, at one setting (default ``issue``: PointMaze, MEGA with KDE refits every optimisation step,
2 x 256 networks, batch 512, 1 env, one optimisation step per env step):

- (a) the floor: a bare eager PyTorch DDPG update of the same networks (LayerNorm/GELU MLPs, the
  clip-normalise-clip input, the raw action into the critic, clipped targets, action l2, the reference's
  order: critic backward and step, then the actor's loss against the updated critic with the critic frozen,
  gradient value clipping, fused Adam where the device has it, Polyak every 40 steps), no TorchRL and no
  tensordict in it;
- (b) ``GoalConditionedAgent.update`` alone on a batch of the same size;
- (c) ``train.py``'s milliseconds per env step at the same settings (``benchmarks/step_breakdown.py``'s
  measurement: the buffer is filled to 2,500 transitions, then ``--steps`` env steps are timed), with each
  phase's share of the step;

and prints the ratios ``c / a`` and ``b / a``. ``--orders`` adds (a), (b) and (c) in the joint order
(``agent.update_order=joint``: both losses first, one backward), measured in the same run.
``--updates-only`` measures (a) and (b) alone, ``--rounds`` times alternating the orders, and prints medians.
``--cpu-preset`` adds the breakdown of ``cpu_pointmaze`` (128 x 2, batch 256, 4 envs, optimise every 2)
and the share of everything but the optimisation step.
``--compile`` adds (b) and (c) with ``agent.compile=true`` (``torch.compile`` of the losses; the compilation
falls in (c)'s dropped first interval). ``--rounds N`` measures each train.py run N times, alternating
between the checkouts, and reports medians: on a shared machine one run's speed drifts by 10-20% from the
next one's, so a before / after figure from single runs can show a gain that is not there, or hide one.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch
from tensordict import TensorDict
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parent))
from step_breakdown import PHASES, run_breakdown  # noqa: E402

from torchrl_mega.agent import GoalConditionedAgent, GoalDDPGLoss, make_actor_critic  # noqa: E402

# name -> (train.py overrides, obs, goal, action dims, max action, hidden, batch, gamma)
SETTINGS: dict[str, tuple[list[str], int, int, int, float, tuple[int, ...], int, float]] = {
    "issue": (
        [
            "+experiment=paper_pointmaze",
            "selector=mega",
            "agent.hidden=[256,256]",
            "train.batch_size=512",
            "train.num_envs=1",
            "train.optimize_every=1",
        ],
        2,
        2,
        2,
        0.95,
        (256, 256),
        512,
        0.98,
    ),
    "cpu_pointmaze_solve": (
        ["+experiment=cpu_pointmaze_solve", "selector=mega"],
        2,
        2,
        2,
        0.95,
        (256, 256),
        512,
        0.98,
    ),
    "paper_pointmaze": (
        ["+experiment=paper_pointmaze", "selector=mega"],
        2,
        2,
        2,
        0.95,
        (512,) * 3,
        2000,
        0.98,
    ),
    "paper_fetch_stack2": (
        ["+experiment=paper_fetch_stack2", "selector=omega"],
        40,
        6,
        4,
        1.0,
        (512,) * 3,
        2000,
        0.98,
    ),
}


class BareDDPG:
    """The floor: the paper's DDPG update written directly in PyTorch, for speed."""

    def __init__(
        self,
        obs: int,
        goal: int,
        act: int,
        max_action: float,
        hidden,
        gamma: float,
        device,
        sequential: bool = True,
    ) -> None:
        self.sequential = sequential

        def mlp(i: int, o: int) -> nn.Sequential:
            layers: list[nn.Module] = []
            for h in hidden:
                layers += [nn.Linear(i, h), nn.LayerNorm(h), nn.GELU()]
                i = h
            return nn.Sequential(*layers, nn.Linear(i, o)).to(device)

        self.actor, self.critic = mlp(obs + goal, act), mlp(obs + goal + act, 1)
        self.target_actor, self.target_critic = copy.deepcopy(self.actor), copy.deepcopy(self.critic)
        for p in [*self.target_actor.parameters(), *self.target_critic.parameters()]:
            p.requires_grad_(False)
        self.mean = torch.zeros(obs + goal, device=device)
        self.std = torch.ones(obs + goal, device=device)
        self.max_action, self.gamma = max_action, gamma
        fused = {"fused": True} if torch.device(device).type in ("cpu", "cuda") else {}
        self.actor_params, self.critic_params = list(self.actor.parameters()), list(self.critic.parameters())
        self.actor_optim = torch.optim.Adam(self.actor_params, lr=1e-3, **fused)
        self.critic_optim = torch.optim.Adam(self.critic_params, lr=1e-3, **fused)
        self.steps = 0

    def _x(self, o, g):
        return ((torch.cat([o, g], -1).clamp(-200, 200) - self.mean) / self.std).clamp(-5, 5)

    def _pi(self, net, o, g):
        return self.max_action * torch.tanh(net(self._x(o, g)))

    def _q(self, net, o, g, a):
        return net(torch.cat([self._x(o, g), a], -1))

    def _actor_loss(self, o, g) -> torch.Tensor:
        action = self._pi(self.actor, o, g)
        for p in self.critic_params:  # the actor's loss sends no gradient into the critic
            p.requires_grad_(False)
        loss = -self._q(self.critic, o, g, action).mean() + 0.1 * (action / self.max_action).pow(2).mean()
        for p in self.critic_params:
            p.requires_grad_(True)
        return loss

    @staticmethod
    def _clip(params) -> None:
        grads = [p.grad for p in params]
        torch._foreach_clamp_min_(grads, -5.0)
        torch._foreach_clamp_max_(grads, 5.0)

    def update(self, o, g, a, r, o2, g2, terminated) -> torch.Tensor:
        with torch.no_grad():
            next_q = self._q(self.target_critic, o2, g2, self._pi(self.target_actor, o2, g2))
            target = (r + self.gamma * (~terminated) * next_q).clamp(-1.0 / (1.0 - self.gamma), 0.0)
        critic_loss = (self._q(self.critic, o, g, a) - target).pow(2).mean()
        self.actor_optim.zero_grad(set_to_none=True)
        self.critic_optim.zero_grad(set_to_none=True)
        if self.sequential:  # the critic's step, then the actor against the updated critic
            critic_loss.backward()
            self._clip(self.critic_params)
            self.critic_optim.step()
            self._actor_loss(o, g).backward()
            self._clip(self.actor_params)
        else:  # both losses, one backward
            (critic_loss + self._actor_loss(o, g)).backward()
            self._clip((*self.critic_params, *self.actor_params))
            self.critic_optim.step()
        self.actor_optim.step()
        self.steps += 1
        if self.steps % 40 == 0:
            with torch.no_grad():
                torch._foreach_lerp_(list(self.target_critic.parameters()), self.critic_params, 0.05)
                torch._foreach_lerp_(list(self.target_actor.parameters()), self.actor_params, 0.05)
        return critic_loss.detach()


def median_ms(fn: Callable[[], object], repeats: int, device: str, warmup: int = 10) -> float:
    def sync() -> None:
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        sync()
        start = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3


def measure_updates(
    setting: str, device: str, repeats: int, compiled: bool = False, order: str = "sequential"
) -> tuple[float, float, float | None]:
    """``(floor ms, our update ms, our compiled update ms or None)`` on the same random batch, in the given
    update order (``"sequential"``, the reference's, or ``"joint"``)."""
    _, obs, goal, act, max_action, hidden, batch, gamma = SETTINGS[setting]

    def t(*shape):
        return torch.randn(*shape, device=device)

    o, g, a, o2, g2 = t(batch, obs), t(batch, goal), t(batch, act).clamp(-1, 1), t(batch, obs), t(batch, goal)
    r = -torch.ones(batch, 1, device=device)
    done = torch.zeros(batch, 1, dtype=torch.bool, device=device)
    bare = BareDDPG(obs, goal, act, max_action, hidden, gamma, device, sequential=order == "sequential")
    floor = median_ms(lambda: bare.update(o, g, a, r, o2, g2, done), repeats, device)

    def make_agent(**kwargs) -> GoalConditionedAgent:
        actor, critic, normalizer = make_actor_critic(obs, goal, act, max_action, hidden=hidden)
        loss = GoalDDPGLoss(actor, critic, gamma=gamma, max_action=max_action)
        return GoalConditionedAgent(actor, critic, normalizer, loss, update_order=order, **kwargs).to(device)

    agent = make_agent()
    # a fresh batch per call, as replay gives (the loss writes its TD errors into the batch, which would make
    # a compiled update recompile for a reused one); building it costs ~11 us, 0.1% of an update
    ours = median_ms(lambda: agent.update(as_batch(o, g, a, r, o2, g2, done)), repeats, device)
    if not compiled:
        return floor, ours, None
    fast_agent = make_agent(compile=True)
    fast = median_ms(
        lambda: fast_agent.update(as_batch(o, g, a, r, o2, g2, done)), repeats, device, warmup=20
    )
    return floor, ours, fast


def as_batch(o, g, a, r, o2, g2, done) -> TensorDict:
    """The floor's tensors as the replay batch our agent reads."""
    return TensorDict(
        {
            "observation": o,
            "desired_goal": g,
            "action": a,
            "next": {"observation": o2, "desired_goal": g2, "reward": r, "done": done, "terminated": done},
        },
        [o.shape[0]],
        device=o.device,
    )


def medians(runs: list[dict[str, float]]) -> dict[str, float]:
    """Each figure's median over repeated measurements (shares too, so they need not sum to exactly 1)."""
    return {key: statistics.median(run[key] for run in runs) for key in runs[0]}


def report_updates(args: argparse.Namespace) -> None:
    """(a) and (b) in both update orders, ``--rounds`` times alternated; the medians and every round."""
    rounds: dict[str, list[float]] = {}
    for _ in range(max(1, args.rounds)):
        for order in ("sequential", "joint"):
            floor, ours, _ = measure_updates(args.setting, args.device, args.repeats, order=order)
            rounds.setdefault(f"(a) floor, {order}", []).append(floor)
            rounds.setdefault(f"(b) GoalConditionedAgent.update, {order}", []).append(ours)
    print(f"setting {args.setting} on {args.device}, {args.threads} torch thread(s), {args.rounds} rounds")
    print("| | median ms | rounds (ms) |\n|---|---|---|")
    for name, values in rounds.items():
        print(f"| {name} | {statistics.median(values):.2f} | {', '.join(f'{v:.2f}' for v in values)} |")


def extra_overrides(name: str) -> list[str]:
    """The train.py overrides a measured variant's name stands for."""
    return [f"agent.{setting}" for setting in ("compile=true", "update_order=joint") if setting in name]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--setting", choices=sorted(SETTINGS), default="issue")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--steps", type=int, default=15_000, help="train.py env steps measured for (c)")
    parser.add_argument("--repeats", type=int, default=200, help="timed updates for (a) and (b)")
    parser.add_argument("--cpu-preset", action="store_true", help="also break down cpu_pointmaze")
    parser.add_argument("--timeout", type=float, default=None, help="seconds for each train.py run")
    parser.add_argument(
        "--compile", action="store_true", help="also measure (b) and (c) with agent.compile=true"
    )
    parser.add_argument(
        "--rounds", type=int, default=1, help="train.py runs per checkout, alternated; medians reported"
    )
    parser.add_argument(
        "--orders", action="store_true", help="also measure (a), (b), (c) with agent.update_order=joint"
    )
    parser.add_argument("--updates-only", action="store_true", help="(a) and (b) only, no train.py runs")
    parser.add_argument(
        "--before",
        type=Path,
        default=None,
        help="another checkout (e.g. an older commit) to measure (c) in too",
    )
    args = parser.parse_args()
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        sys.exit("error: no CUDA device is visible: run this on a GPU machine (or pass --device cpu)")
    torch.set_num_threads(args.threads)
    if args.updates_only:
        report_updates(args)
        return
    floor, ours, fast = measure_updates(args.setting, args.device, args.repeats, args.compile)
    joint = measure_updates(args.setting, args.device, args.repeats, order="joint") if args.orders else None
    overrides = SETTINGS[args.setting][0]
    preset = overrides[0].split("=", 1)[1]
    roots: dict[str, Path | None] = {"now": None}
    if args.compile:
        roots["now, agent.compile=true"] = None
    if args.orders:
        roots["now, agent.update_order=joint"] = None
    if args.before:
        roots["before"] = args.before.resolve()
    runs: dict[str, list[dict[str, float]]] = {name: [] for name in roots}
    cpu_runs: dict[str, list[dict[str, float]]] = {name: [] for name in roots}
    for _ in range(max(1, args.rounds)):
        for name, root in roots.items():
            runs[name].append(
                run_breakdown(
                    preset,
                    args.steps,
                    device=args.device,
                    threads=args.threads,
                    overrides=overrides[1:] + extra_overrides(name),
                    interval=max(500, args.steps // 10),
                    timeout=args.timeout,
                    root=root,
                )
            )
            if args.cpu_preset:
                cpu_runs[name].append(
                    run_breakdown(
                        "cpu_pointmaze",
                        args.steps,
                        threads=args.threads,
                        overrides=extra_overrides(name) or None,
                        timeout=args.timeout,
                        root=root,
                    )
                )
    steps = {name: medians(r) for name, r in runs.items()}
    cpus = {name: medians(r) for name, r in cpu_runs.items() if r}
    print(
        f"setting {args.setting} on {args.device}, {args.threads} torch thread(s), torch {torch.__version__}"
        + (f"; train.py figures are medians of {args.rounds} alternated runs" if args.rounds > 1 else "")
    )
    for name, r in runs.items():
        if len(r) > 1:
            print(
                f"(c) {name}, ms per env step of each run: " + ", ".join(f"{x['ms_per_step']:.2f}" for x in r)
            )
    print("| | ms | ratio to (a) |\n|---|---|---|")
    print(f"| (a) floor: bare PyTorch update | {floor:.2f} | 1.00 |")
    print(f"| (b) GoalConditionedAgent.update | {ours:.2f} | {ours / floor:.2f} |")
    if fast is not None:
        print(f"| (b) GoalConditionedAgent.update, compile=True | {fast:.2f} | {fast / floor:.2f} |")
    if joint is not None:
        print(f"| (a) floor, joint order | {joint[0]:.2f} | {joint[0] / floor:.2f} |")
        print(f"| (b) GoalConditionedAgent.update, joint order | {joint[1]:.2f} | {joint[1] / floor:.2f} |")
    for name, step in steps.items():
        label = "(c) train.py per env step" + (
            f", before ({args.before})" if name == "before" else "" if name == "now" else f", {name}"
        )
        print(f"| {label} | {step['ms_per_step']:.2f} | {step['ms_per_step'] / floor:.2f} |")
    for name, step in steps.items():
        print(f"\n(c) {name}, phases: " + ", ".join(f"{p} {100 * step[p]:.1f}%" for p in PHASES))
    for name, cpu in cpus.items():
        print(
            f"\ncpu_pointmaze ({name}): {cpu['ms_per_step']:.2f} ms per env step; everything but the "
            f"optimisation step {100 * (1 - cpu['optimisation']):.1f}% ("
            + ", ".join(f"{p} {100 * cpu[p]:.1f}%" for p in PHASES)
            + ")"
        )


if __name__ == "__main__":
    main()
