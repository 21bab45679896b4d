"""Type stubs of promp_rollout._native (the PyO3 extension). Shapes: N demonstrations, T time
steps, D joints, R recorded rollouts; arrays are float64."""

from os import PathLike
from typing import Any, List, Mapping, Optional, Sequence, Tuple, Union, overload

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike
Config = Union[None, Mapping[str, Any], str, PathLike]
# A preset's name, a dict shaped like the [system] table (a described chain:
# {"kind": "chain", "links": [{"mass": 1.0, "length": 0.5, "damping": 0.0}, ...]}), or None
# (the config's own system).
System = Union[None, str, Mapping[str, Any]]

__version__: str

class PrompRolloutError(ValueError):
    """A bad input or a failed run; the message is the command line's one-line error."""

class Demos:
    """Demonstrations on one uniform time grid."""

    @staticmethod
    def from_arrays(t: ArrayLike, q: ArrayLike, dq: Optional[ArrayLike] = None, u: Optional[ArrayLike] = None) -> "Demos":
        """t [T] (uniform, T >= 2), q [N, T, D]; dq [N, T, D] (default: central differences of q);
        u [N, T-1, D] (needed by learned models and clipping)."""
    def __reduce__(self) -> Tuple[Any, ...]:
        """Pickles as Demos.from_arrays(t, q, dq, u)."""
    @property
    def t(self) -> np.ndarray:
        """Times [T], s."""
    @property
    def q(self) -> np.ndarray:
        """Positions [N, T, D], rad."""
    @property
    def dq(self) -> np.ndarray:
        """Velocities [N, T, D], rad/s."""
    @property
    def u(self) -> Optional[np.ndarray]:
        """Motor signals [N, T-1, D] held over each step, or None."""
    def __len__(self) -> int: ...

class ProMP:
    """N(mu_w, Sigma_w) over basis weights, on the time grid it was fitted on."""

    @overload
    def mean(self, t: float) -> np.ndarray:
        """Position mean [D] at one time."""
    @overload
    def mean(self, t: ArrayLike) -> np.ndarray:
        """Position means [len(t), D]."""
    @overload
    def std(self, t: float) -> np.ndarray:
        """Position standard deviation [D] (with the observation noise)."""
    @overload
    def std(self, t: ArrayLike) -> np.ndarray:
        """Position standard deviations [len(t), D]."""
    @overload
    def cov(self, t: float) -> np.ndarray:
        """Position covariance [D, D] (with the observation noise)."""
    @overload
    def cov(self, t: ArrayLike) -> np.ndarray:
        """Position covariances [len(t), D, D]."""
    def sample(self, n: int, seed: int = 1) -> np.ndarray:
        """n position trajectories [n, T, D] of weights drawn from N(mu_w, Sigma_w)."""
    def condition(self, t: float, q: Sequence[float], std: float = 1e-3) -> "ProMP":
        """The ProMP conditioned on positions q [D] observed at t with noise N(0, std^2 I)."""
    def to_json(self) -> str:
        """The JSON `promp-rollout fit` writes."""
    @staticmethod
    def from_json(text: str) -> "ProMP":
        """A ProMP from fit's JSON."""
    def __reduce__(self) -> Tuple[Any, ...]:
        """Pickles as ProMP.from_json(to_json()) (exact)."""
    @property
    def t(self) -> np.ndarray:
        """Times [T] of its grid, s."""
    @property
    def dof(self) -> int: ...
    @property
    def mu_w(self) -> np.ndarray:
        """Mean weights [D*M], joint-major."""
    @property
    def sigma_w(self) -> np.ndarray:
        """Weight covariance [D*M, D*M]."""

class Result:
    """What batch_eval produced."""

    @property
    def summary(self) -> dict:
        """summary.json as a dict."""
    @property
    def rollouts(self) -> np.ndarray:
        """States [R, T, 2D] ([q1, dq1, ...]) of the first R = output.csv_rollouts rollouts."""
    @property
    def controls(self) -> np.ndarray:
        """Applied signals [R, T-1, D] of the same rollouts."""
    def write(self, out: Union[str, PathLike]) -> list:
        """Writes batch-eval's files into out; returns their paths (not after unpickling)."""
    def __reduce__(self) -> Tuple[Any, ...]:
        """Pickles as its summary JSON, rollouts and controls."""

def demos(system: System, n: int, seed: int = 1, config: Config = None) -> Demos:
    """n demonstrations of system ("linear", "pendulum", "double-pendulum", "quad-pendulum",
    "panda", "ur5", a described chain as a dict, or a robot's URDF as {"kind": "urdf",
    "urdf": PATH})."""

def fit(
    demos: Demos,
    basis: Optional[int] = None,
    width: Optional[float] = None,
    ridge: Optional[float] = None,
    obs_noise: Optional[float] = None,
) -> ProMP:
    """Fits a ProMP to the demonstrations' positions (what `promp-rollout fit` does); each
    None takes `[promp]` of configs/default.toml (50, 0.2, 1e-7, 1e-3)."""

def batch_eval(
    config: Config = None,
    demos: Optional[Demos] = None,
    promp: Optional[ProMP] = None,
    settings: Optional[Mapping[str, Any]] = None,
    threads: Optional[int] = None,
    progress: bool = True,
    *,
    # aliases: begin (generated from src/config/aliases.rs)
    system: str = ...,
    n_demos: int = ...,
    via: Sequence[Union[Tuple[float, Sequence[float]], Tuple[float, Sequence[float], float]]] = ...,
    push: Tuple[float, Sequence[float]] = ...,
    rollouts: int = ...,
    model: str = ...,
    law: str = ...,
    pd: bool = ...,
    clip: bool = ...,
    online: bool = ...,
    online_batch: int = ...,
    backend: str = ...,
    seed: int = ...,
    # aliases: end
    **dotted: Any,
) -> Result:
    """promp-rollout batch-eval: config a dict shaped like the TOML, a path, or None (the
    embedded default); `settings` and dotted keyword arguments (`**{"control.pd_gain_scale": 1.0}`)
    set single TOML keys like `--set`; keyword overrides named after the flags; `threads` runs it
    in a rayon pool of its own (None: the global pool; the numbers do not depend on it);
    `progress`: a line on stderr for a run that takes a while. `system` may also be a dict
    shaped like the [system] table (a described chain). Writes no file."""

def simulate(
    system: System,
    state: Sequence[float],
    torque: Sequence[float],
    steps: int,
    dt: Optional[float] = None,
    substeps: Optional[int] = None,
    config: Config = None,
) -> np.ndarray:
    """States [steps + 1, 2D] under a constant torque (what `promp-rollout simulate` prints)."""

class SweepPlan:
    """A grid's points, expanded, resolved and validated (promp-rollout sweep's plan)."""

    def __init__(self, grid: Union[str, PathLike, Mapping[str, Any]], base: Config = None) -> None: ...
    @property
    def default_out(self) -> str: ...
    @property
    def run_ids(self) -> list: ...
    @property
    def keys(self) -> list: ...
    def __len__(self) -> int: ...
    def todo(self, out: Union[str, PathLike], resume: bool = True, retry_failed: bool = False) -> Tuple[list, int]:
        """The planned points' JSON that out/runs.jsonl lacks, and how many it holds."""
    def run_local(
        self,
        out: Union[str, PathLike],
        resume: bool = True,
        retry_failed: bool = False,
        jobs: Optional[int] = None,
        progress: Any = None,
    ) -> Tuple[int, int, int, int]:
        """The local sweep; (total, skipped, ran, failed)."""
    def open_log(self, out: Union[str, PathLike], resume: bool = True) -> "SweepLog": ...
    def write_results(self, out: Union[str, PathLike]) -> None: ...
    def error_row(self, point: str, message: str) -> str: ...

class SweepLog:
    """A sweep's runs.jsonl, open for the rows workers return."""

    def append(self, line: str) -> Tuple[str, bool]: ...
    def close(self) -> None: ...

def run_point(point: str, threads: Optional[int] = None) -> str:
    """Runs one planned point (SweepPlan.todo's JSON); its runs.jsonl line."""

# The native half of promp_rollout.reproduce (python/promp_rollout/_reproduce.py).

def reproduce_options(quick: bool = False, seeds: Optional[int] = None, set: Sequence[str] = ..., only: Sequence[str] = ...) -> str:
    """The options of `promp-rollout reproduce` as JSON, checked."""

def reproduce_pairs(options_json: str) -> List[Tuple[int, str, str, str, int]]:
    """Every (preset, seed) pair: (index, key, experiment, preset, seed), in --shard's order."""

def reproduce_done(out: Union[str, PathLike]) -> List[str]:
    """The keys of the pairs out/runs.jsonl holds."""

def reproduce_run_pair(options_json: str, index: int, threads: Optional[int] = None) -> str:
    """Runs pair `index` under both controllers; its checkpoint line."""

class ReproduceLog:
    """out/runs.jsonl of a chapter, open for the lines workers return."""

    def __init__(self, out: Union[str, PathLike], restart: bool) -> None: ...
    def append(self, line: str) -> None: ...
    def close(self) -> None: ...

def reproduce_report(
    options_json: str,
    out: Union[str, PathLike],
    resume: bool = True,
    collect: Sequence[Union[str, PathLike]] = ...,
    progress: bool = True,
    earlier_seconds: float = 0.0,
) -> Tuple[List[str], List[str], float]:
    """Writes the report (running what out/runs.jsonl lacks, or nothing with `collect`);
    `earlier_seconds` (pairs the caller ran elsewhere first) is added to its wall time."""
