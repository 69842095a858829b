"""Train a goal-conditioned agent with MEGA-style goal selection: the paper's Algorithm 1.

python train.py                                   # short FetchReach run (CPU, a few minutes)
python train.py env=pointmaze selector=mega       # the paper's PointMaze
python train.py -m seed=0,1 agent=ddpg,td3        # a sweep (add hydra/launcher=joblib for parallel jobs)
python train.py resume=outputs/2026-12-14/20-00-00  # continue a stopped run (README: what may change)
"""

from __future__ import annotations

import os
import signal
import sys


def _stopped_at_start(signum: int, frame: object) -> None:
    """Ctrl-C before the run is built (imports, composing the config, building it): one line, not a traceback
    (nothing is written before then; a resumed run's checkpoint is untouched)."""
    resume = "resume=" in " ".join(sys.argv)
    what = "resumed; its checkpoint is unchanged" if resume else "started; nothing to resume"
    os.write(2, f"stopped before training {what}\n".encode())
    os._exit(128 + signum)


if __name__ == "__main__":  # (until RunGuard takes SIGINT over; before the imports, which take seconds)
    signal.signal(signal.SIGINT, _stopped_at_start)

# ruff: noqa: E402
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tqdm import tqdm

from torchrl_mega.agent import NonFiniteLossError
from torchrl_mega.envs import UnknownEnvError
from torchrl_mega.keys import DEFAULT_KEYS as KEYS  # train.py's envs use the default layout
from torchrl_mega.training import (
    ConfigError,
    EpisodeStats,
    MetricMeans,
    MissingCheckpointError,
    NonFiniteError,
    OptimizationSchedule,
    RunFinished,
    RunGuard,
    RunProgress,
    RunStopped,
    apply_resume_changes,
    check_finite,
    desired_goal_coverage,
    divergence_advice,
    evaluate,
    exploration_metrics,
    finite_actions,
    load_checkpoint,
    make_agent,
    make_collector,
    make_eval_env,
    make_logger,
    make_relabeler,
    make_replay,
    make_reward_fn,
    make_selector,
    make_timer,
    make_train_env,
    restore_training_state,
    resume_episodes,
    save_checkpoint,
    setup_run,
    training_state,
    write_summary,
)
from torchrl_mega.training.checkpoint import CheckpointWriteError
from torchrl_mega.training.cli import exit_on_bad_overrides
from torchrl_mega.training.guard import disk_error_advice, is_disk_error, quiet_file_logging

CONF_DIR = Path(__file__).parent / "conf"


def train(
    cfg: DictConfig, run_dir: Path, resume_from: Path | None = None, guard: RunGuard | None = None
) -> dict[str, float]:
    guard = guard or RunGuard(run_dir)  # (not entered: no lock, no signal handling, never asks to stop)
    # --- build: env, agent, replay, SELECT -------------------------------------------------------------
    reward_fn = make_reward_fn(cfg)
    eval_env = make_eval_env(cfg)
    agent = make_agent(cfg, eval_env)
    relabeler = make_relabeler(cfg, reward_fn)
    replay = make_replay(cfg, relabeler)
    selector = make_selector(cfg, replay=replay, agent=agent, reward_fn=reward_fn, env=eval_env)
    train_env = make_train_env(cfg, selector, reward_fn)
    schedule = OptimizationSchedule(cfg.train.optimize_every, cfg.train.min_buffer)
    progress = RunProgress.every(cfg.train.eval_every, cfg.train.log_every, cfg.train.checkpoint_every)
    exploration = exploration_metrics(cfg)  # PointMaze: maze cells reached by the stored achieved goals
    episodes, losses = EpisodeStats(), MetricMeans()
    # what a checkpoint holds besides the replay: a resumed run goes on as if never stopped
    stateful = dict(
        agent=agent, selector=selector, schedule=schedule, progress=progress, episodes=episodes, losses=losses
    )
    if resume_from is not None:
        state = load_checkpoint(resume_from, replay)
        restore_training_state(state, **stateful)
        apply_resume_changes(cfg, agent=agent, progress=progress)  # a new learning rate, new cadences
        # the envs restart: the episodes they were in end where they stopped, and the envs' first ones where
        # those would have ended (so that the buffer grows at the same env steps as had the run not stopped)
        resume_episodes(train_env, replay.writer, cfg.env.max_episode_steps)
        train_env.set_seed(int(cfg.seed) + progress.env_steps)
    logger = make_logger(cfg, run_dir, progress.env_steps)  # drops rows logged after the checkpoint

    def checkpoint(last_batch: TensorDictBase) -> None:
        check_finite(agent, progress.env_steps, last_batch)  # diverged weights are never saved
        state = training_state(OmegaConf.to_container(cfg, resolve=True), **stateful)
        save_checkpoint(run_dir, state, replay if cfg.train.checkpoint_replay else None)

    def log(values: dict[str, float]) -> None:
        check_finite(agent, progress.env_steps)
        for name, value in values.items():
            logger.log_scalar(name, value, step=progress.env_steps)

    def test() -> float:
        result = evaluate(
            eval_env,
            greedy,
            cfg.train.eval_episodes,
            cfg.env.max_episode_steps,
            success=cfg.env.eval_success,
        )
        progress.record_test(result["test_success"], cfg.train.success_threshold, cfg.train.success_evals)
        log(result)
        return result["test_success"]

    # --- loop: collect with the exploration policy, store, optimise, evaluate ---------------------------
    # (a diverged actor stops the run before an env acts on its actions)
    policy = finite_actions(
        agent.exploration_policy(train_env.action_spec, noise=cfg.agent.action_noise, eps=cfg.agent.epsilon)
    )
    greedy = finite_actions(agent.actor)
    collector = make_collector(cfg, train_env, policy, collected=progress.env_steps)
    timer = make_timer(cfg, train_env, progress.env_steps)  # train.timing=true: where each step's time goes
    bar = tqdm(
        total=cfg.train.total_steps, initial=progress.env_steps, disable=not cfg.train.progress, unit="step"
    )
    for batch in timer.timed(collector, "env"):
        n = batch.numel()
        progress.env_steps += n
        progress.episodes += episodes.add_batch(batch)
        with timer.phase("store"):
            # the exploration policy feeds the normaliser the states it acts on; during the random warm-up
            # it is not called, and the states seen are (observation, the env's goal), as the reference's
            if progress.env_steps - n < cfg.train.random_steps:
                agent.normalizer.update(torch.cat([batch[KEYS.observation], batch[KEYS.env_goal]], -1))
            replay.extend(batch)
        relabeler.future_only = progress.env_steps < cfg.train.relabel_warmup_steps
        for _ in range(schedule.calls_for(n)):  # from env step 1, the warm-up included
            if schedule.updates(len(replay)):  # the agent waits for min_buffer stored transitions
                with timer.phase("relabel"):
                    sample = replay.sample().to(cfg.device)
                with timer.phase("optimisation"):
                    losses.add(agent.update(sample))
                progress.optim_steps += 1
            with timer.phase("density"):  # density refits and the selectors' other models, on their cadences
                selector.optimization_step(schedule.calls)
        end = progress.env_steps >= cfg.train.total_steps  # then the final evaluation and checkpoint follow
        if progress.eval_cadence.due(progress.env_steps) and not end:
            with timer.phase("evaluation"):
                bar.set_postfix(test_success=f"{test():.2f}")
        if progress.log_cadence.due(progress.env_steps):
            with timer.phase("logging"):
                log(
                    {
                        **losses.flush(),
                        **episodes.flush(progress.env_steps),
                        **selector.metrics(),
                        **timer.flush(progress.env_steps),
                        "optim_steps": progress.optim_steps,
                        "buffer_size": len(replay),
                        "desired_goal_coverage": desired_goal_coverage(replay, reward_fn),
                        **exploration(replay),
                    }
                )
        if progress.checkpoint_cadence.due(progress.env_steps) and not end:
            with timer.phase("checkpoint"):
                checkpoint(batch)
        bar.update(n)
        solved = cfg.train.stop_at_success and progress.solved_at is not None  # this project's success rule
        if end or solved or guard.stop_requested:  # SIGINT / SIGTERM: stop after a whole step
            break
    bar.close()
    collector.shutdown()
    if guard.stop_requested and progress.env_steps < cfg.train.total_steps:  # save, say how to go on
        checkpoint(batch)
        raise guard.stopped(progress.env_steps)

    # --- finish: a last evaluation (a solved run has just had it) and checkpoint -----------------------
    if not solved:
        test()
    checkpoint(batch)
    summary = progress.summary()
    write_summary(run_dir, summary, solved=solved)
    print(
        f"done: {cfg.env.name} / {cfg.selector.name} / {cfg.agent.name}, {summary['env_steps']} env steps, "
        f"{summary['optim_steps']} optimisation steps: test success {summary['test_success']:.2f} "
        f"(best {summary['best_test_success']:.2f}); logs and checkpoint in {run_dir}"
    )
    return summary


@hydra.main(config_path="conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> float:
    hydra_cfg = HydraConfig.get()
    run_dir = Path(hydra_cfg.runtime.output_dir)
    quiet_file_logging()  # a full disk: train.log drops records (the console has them) instead of tracebacks
    try:
        cfg, run_dir, resume_from = setup_run(cfg, run_dir, list(hydra_cfg.overrides.task))
        with RunGuard(run_dir) as guard:  # one process per run directory; SIGINT / SIGTERM stop cleanly
            summary = train(cfg, run_dir, resume_from, guard)
    except RunFinished as finished:  # resume= of a finished run
        print(finished)
        summary = finished.summary
    except RunStopped as stop:
        print(f"stopped: {stop}", file=sys.stderr)
        if stop.previous is not _stopped_at_start:  # (ours is no launcher's: it says training never started)
            stop.hand_over()  # to a launcher's own handler, if any (submitit's requeues the job)
        sys.exit(stop.exit_code)
    except (NonFiniteLossError, NonFiniteError) as err:
        print(f"error: {err}; {divergence_advice(run_dir, cfg.agent.lr)}", file=sys.stderr)
        sys.exit(3)
    except CheckpointWriteError as err:  # a full disk at a save: the last good checkpoint is kept
        _exit_on_disk_error(str(err))
    except (ConfigError, UnknownEnvError, MissingCheckpointError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    except OSError as err:  # a full or read-only disk between saves (the logs)
        if not is_disk_error(err):
            raise
        _exit_on_disk_error(disk_error_advice(run_dir, err))
    # what a sweeper (e.g. Optuna) optimises: train.objective is test_success, best_ or mean_test_success
    return summary[cfg.train.objective]


def _exit_on_disk_error(message: str) -> None:
    print(f"error: {message}", file=sys.stderr, flush=True)
    sys.stdout.flush()
    if __name__ != "__main__":  # main() called by a process that goes on (a campaign job): end the call only
        raise SystemExit(1)
    os._exit(1)  # not sys.exit: the logs' file objects would fail again at exit, each with a traceback


def _resume_in_place(argv: list[str]) -> list[str]:
    """``resume=DIR`` runs in DIR (its train.log goes on there; its .hydra/ keeps the run's start), not in
    a new, otherwise empty outputs/<date>/<time>/."""
    resume = [arg.split("=", 1)[1] for arg in argv if arg.startswith("resume=")]
    if not resume or any(arg in ("-m", "--multirun") or arg.startswith("hydra.run.dir=") for arg in argv):
        return argv
    return [*argv, f"hydra.run.dir={resume[-1]}", "hydra.output_subdir=null"]


if __name__ == "__main__":
    exit_on_bad_overrides(CONF_DIR)
    sys.argv[1:] = _resume_in_place(sys.argv[1:])
    main()
