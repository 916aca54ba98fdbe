#!/usr/bin/env python3
"""Mutation testing (mutmut 3) of the safety layer, the lift firmware core and the drivers'
command paths: how many deliberately broken copies of the code the default suite catches.

    nice -n 19 .venv/bin/python scripts/mutation.py [safety|firmware|drivers|all] [--json]

Slow (minutes per target), so it is not part of the default suite. For each target it builds a
private working directory ``.mutmut/<target>/`` (ignored by git, outside the test collection):
a link named after the package the tests import (``yor_host`` or ``yor_lift_fw``), links to the
test and data trees, and a ``pyproject.toml`` with the target's ``[tool.mutmut]`` block. mutmut
copies the package into ``mutants/`` there, mutates the target's files and runs, for every
mutant, only the tests that called the mutated function (from the target's test directories).

Why the working directory: mutmut names a mutant after its file's path (``yor_host/safety/x.py``
-> ``yor_host.safety.x``) and only switches a mutant on inside a module of that name, so the
mutated copy must be importable under the package's real name, ahead of the editable install
(which maps ``host/yor_host``; mutmut puts ``mutants/`` first on ``sys.path``). The firmware's
own tests import the core as ``lift`` (their conftest puts ``lib/`` on ``sys.path``) while the
host and the simulator import it as ``yor_lift_fw``: one finder makes ``lift`` and ``lift.*``
the same module objects as ``yor_lift_fw`` and ``yor_lift_fw.*``, so both see the mutant.

Score = killed (a test failed, or the run timed out) / all mutants; a mutant no selected test
reaches counts as not killed. The target's tests are a subset of the default suite, so the score
is a lower bound of what the default suite kills. ``--sample N`` tests a fixed random sample of N
mutants per module (an estimate, printed with its 95 % interval); ``--resume`` goes on with the
mutants not tested yet; ``--quick TESTS`` tests those against a fixed list of test files instead
of mutmut's per-mutant selection (sooner, still a lower bound); ``--again TESTS`` re-tests the
mutants left alive against new test files only and reports the score before and after. Results
are left in ``.mutmut/<target>/mutants/`` for ``mutmut show <name>`` (run from
``.mutmut/<target>/``).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import fnmatch
import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import math
import os
import random
import shutil
import subprocess
import sys
import threading
import time
import types
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
WORK = REPO / ".mutmut"

# Trees the tests read beside the package (the copies live in mutants/, the tests' REPO there).
SHARED = ("tests", "host", "firmware", "config", "sim", "docs", "client")


@dataclass(frozen=True)
class Target:
    """What one run mutates and which tests it runs."""

    package: str  # the import name the tests use for the mutated copy
    source: str  # the package's directory in the repository
    mutate: tuple[str, ...]  # globs, relative to the working directory, of the mutated files
    tests: tuple[str, ...]  # pytest paths (relative to the repository) that may kill them
    why: str
    # Only these functions' mutants (fnmatch patterns of mutmut's names, module.x_function or
    # module.xǁClassǁmethod): the command paths of files that also hold other code.
    functions: tuple[str, ...] = ()
    # Tests that cannot pass in the copy (they compare the repository's paths): left out.
    deselect: tuple[str, ...] = ()


TARGETS: dict[str, Target] = {
    "safety": Target(
        package="yor_host", source="host/yor_host", mutate=("yor_host/safety/*.py",),
        tests=("tests/safety", "tests/arm/test_park.py"),
        why="the whole safety layer (host/yor_host/safety/)"),
    "firmware": Target(
        package="yor_lift_fw", source="firmware/pico_lift/lib/lift",
        mutate=("yor_lift_fw/*.py",),
        # Not tests/firmware/test_board_module.py, test_flash.py, test_emulated_pico.py and
        # test_pio_quadrature.py: they run the core in a MicroPython process or the PIO
        # emulator, where no mutant is switched on (mutmut switches mutants in this process).
        tests=("firmware/pico_lift/tests", "tests/firmware/test_lift_evidence_host.py",
               "tests/firmware/test_watchdog_hang.py", "tests/firmware/test_core_edges.py",
               "tests/test_lift_protocol_properties.py", "tests/test_lift_driver.py"),
        why="the lift firmware core (firmware/pico_lift/lib/lift/)"),
    "drivers": Target(
        package="yor_host", source="host/yor_host",
        mutate=("yor_host/hal/spark_frames.py", "yor_host/hal/piper_frames/codec.py",
                "yor_host/hal/piper_frames/commands.py", "yor_host/hal/piper_frames/joints.py",
                "yor_host/hal/piper_frames/mit.py", "yor_host/hal/lift.py"),
        # The drivers' and frames' tests (not the swerve tools', configuration's or
        # socketcand's: other code, and real-time tests that a loaded machine makes fail; not
        # the grippers' either: hal/gripper.py's tests run the emulated servos on the wall
        # clock, and its clamps are left out for that reason).
        tests=("tests/hal/test_spark_frames.py", "tests/hal/test_spark_driver.py",
               "tests/hal/test_swerve_driver.py", "tests/hal/test_piper_frames.py",
               "tests/hal/test_piper_driver.py", "tests/test_lift_driver.py"),
        why="the drivers' command paths: what clamps or encodes a command onto a wire",
        deselect=("tests/hal/test_spark_frames.py::test_spec_loads_every_frame_of_reves_file",),
        functions=(
            # SPARK MAX (base): a signal's value -> raw bits (scale, clamp, range), the frame.
            *(f"yor_host.hal.spark_frames.{f}" for f in (
                "xǁSignalDefǁto_raw", "xǁSignalDefǁclamp", "xǁSignalDefǁraw_limits",
                "xǁSparkFramesǁencode", "xǁSparkFramesǁarbitration_id", "x__encode_plan",
                "x_enabled_bitfield")),
            # PiPER (arms): the shared clamps, MIT / joint / mode / enable / gripper encoders.
            "yor_host.hal.piper_frames.codec.*",
            *(f"yor_host.hal.piper_frames.mit.{f}" for f in (
                "xǁ*ǁmax_int", "xǁ*ǁrange", "xǁ*ǁto_uint", "x_mit_checksum", "x_pack_mit",
                "x__mit_consts", "x__mit_clamp", "x__mit_data", "x_encode_mit",
                "x_encode_mit_arm")),
            *(f"yor_host.hal.piper_frames.joints.{f}" for f in (
                "x_rad_to_mdeg", "x__pair_frames", "x_encode_joint_targets",
                "x_encode_joint_targets_mdeg")),
            "yor_host.hal.piper_frames.commands.x_encode_*",
            # Lift (Pico): the velocity / move / stop frames.
            *(f"yor_host.hal.lift.xǁLiftDriverǁ{f}" for f in (
                "_send", "_command", "move_to_travel", "set_velocity", "stop", "home")),
        )),
}

ALIAS = ("lift", "yor_lift_fw")  # the firmware tests' name for the core, and the host's
# The editable installs' packages (pyproject's package-dir, sim's hil_sim) and their trees: the
# ones not mutated are imported from the copies in mutants/ too, so the tests' REPO (mutants/)
# and the packages' own paths agree (tests compare them).
TREES = {"yor_host": "host/yor_host", "yor_lift_fw": "firmware/pico_lift/lib/lift",
         "yor_firmware": "firmware", "yor_client": "client/yor_client", "hil_sim": "sim/hil_sim"}


class _AliasLoader(importlib.abc.Loader):
    def __init__(self, real: str) -> None:
        self.real = real

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> types.ModuleType:
        return importlib.import_module(self.real)

    def exec_module(self, module: types.ModuleType) -> None:
        return None  # already executed under its real name


class AliasFinder(importlib.abc.MetaPathFinder):
    """``import lift.x`` returns the module object ``yor_lift_fw.x`` (no second copy)."""

    def __init__(self, alias: str, real: str) -> None:
        self.alias, self.real = alias, real

    def find_spec(self, fullname: str, path: Sequence[str] | None = None,
                  target: types.ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        if fullname != self.alias and not fullname.startswith(self.alias + "."):
            return None
        real = self.real + fullname[len(self.alias):]
        is_package = hasattr(importlib.import_module(real), "__path__")
        return importlib.machinery.ModuleSpec(fullname, _AliasLoader(real), is_package=is_package)


class TreeFinder(importlib.abc.MetaPathFinder):
    """``import <package>`` from a directory of mutants/ (its submodules follow its path)."""

    def __init__(self, package: str, directory: Path) -> None:
        self.package, self.directory = package, directory

    def find_spec(self, fullname: str, path: Sequence[str] | None = None,
                  target: types.ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        if fullname != self.package:
            return None
        return importlib.util.spec_from_file_location(
            fullname, self.directory / "__init__.py",
            submodule_search_locations=[str(self.directory)])


def _toml_list(items: Sequence[str]) -> str:
    return "[" + ", ".join(json.dumps(i) for i in items) + "]"


def prepare(name: str, target: Target) -> Path:
    """A fresh working directory for ``target``; returns it."""
    work = WORK / name
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    (work / target.package).symlink_to(REPO / target.source, target_is_directory=True)
    for tree in SHARED:
        if (REPO / tree).is_dir():
            (work / tree).symlink_to(REPO / tree, target_is_directory=True)
    block = "\n".join([
        "", "[tool.mutmut]",
        f"source_paths = {_toml_list([target.package])}",
        f"only_mutate = {_toml_list(target.mutate)}",
        f"also_copy = {_toml_list([t for t in SHARED if (REPO / t).is_dir()])}",
        f"pytest_add_cli_args_test_selection = {_toml_list(target.tests)}",
        # -p no:timeout: the suite's per-test timeout is a thread in the forked worker; mutmut
        # has its own (CPU time per mutant) and classifies it as "timeout".
        # -n 0: in mutmut's process (the suite's addopts run two xdist workers, which would
        # import the installed package, not the mutated copy).
        "pytest_add_cli_args = "
        + _toml_list(["-p", "no:timeout", "-n", "0",
                      *(f"--deselect={t}" for t in target.deselect)]),
        "",
    ])
    (work / "pyproject.toml").write_text((REPO / "pyproject.toml").read_text() + block)
    return work


def _generate() -> None:
    """mutmut's own first step of ``run`` (copy, mutate; files already mutated are kept)."""
    from mutmut.__main__ import create_mutants
    from mutmut.mutation.trampoline import set_mutant_under_test
    from mutmut.utils.file_utils import copy_also_copy_files, copy_src_dir, setup_source_paths

    set_mutant_under_test("mutant_generation")
    Path("mutants").mkdir(exist_ok=True)
    copy_src_dir()
    copy_also_copy_files()
    setup_source_paths()
    create_mutants(os.cpu_count() or 2)


def _meta(path: Path) -> dict[str, int | None]:
    """One result file's exit codes (retried: mutmut may be rewriting it right now)."""
    for _ in range(20):
        try:
            codes: dict[str, int | None] = json.loads(path.read_text())["exit_code_by_key"]
            return codes
        except (json.JSONDecodeError, KeyError):
            time.sleep(0.1)
    raise RuntimeError(f"unreadable mutmut result file {path}")


def _results(work: Path) -> dict[str, int | None]:
    """Every mutant's last exit code (None: not tested yet), from mutmut's result files."""
    out: dict[str, int | None] = {}
    for meta in sorted((work / "mutants").rglob("*.py.meta")):
        out.update(_meta(meta))
    return out


def _module(key: str) -> str:
    return key.split("__mutmut_")[0].rsplit(".", 1)[0]


def choose_sample(name: str, per_module: int) -> list[str]:
    """A fixed random sample (seeded by the target's name) of ``per_module`` mutants a module."""
    by_module: dict[str, list[str]] = {}
    for key in sorted(_results(WORK / name)):
        if selected(TARGETS[name], key):
            by_module.setdefault(_module(key), []).append(key)
    rng = random.Random(name)
    return sorted(k for keys in by_module.values()
                  for k in (keys if len(keys) <= per_module else rng.sample(keys, per_module)))


def _import_setup(name: str) -> None:
    """The mutated package and the other trees from mutants/ (see the module docstring)."""
    target, work = TARGETS[name], WORK / name
    for package, tree in TREES.items():
        copy = work / "mutants" / tree
        if package != target.package and (copy / "__init__.py").exists():
            sys.meta_path.insert(0, TreeFinder(package, copy))
    if target.package == ALIAS[1]:
        sys.meta_path.insert(0, AliasFinder(*ALIAS))
    os.environ["CI"] = "true"  # the suite's derandomized hypothesis profile, as in CI
    # The suite's background worker (tests/background.py) is a spawned process that imports the
    # installed package, not the mutated copy: its fixtures would never see the mutant.
    os.environ["YOR_TEST_INLINE"] = "1"


def pytest_in(name: str, args: Sequence[str]) -> int:
    """pytest in mutants/ with the mutant named by $MUTANT_UNDER_TEST switched on."""
    _import_setup(name)
    os.chdir(WORK / name / "mutants")
    sys.path.insert(0, os.getcwd())
    import pytest

    return int(pytest.main(["-x", "-q", "-p", "no:cacheprovider", "-p", "no:timeout",
                            "-p", "no:randomly", "-n", "0", *args]))


# --again: a mutant whose tests run longer than this hangs (killed, as mutmut counts a timeout);
# saved with this exit status.
AGAIN_TIMEOUT_S = 300.0
AGAIN_TIMEOUT_RC = 124


def again(name: str, tests: Sequence[str], match: Sequence[str] = (),
          deselect: Sequence[str] = (), jobs: int = 1) -> dict[str, int]:
    """Each mutant the last run left alive, against ``tests`` only (new tests, a quick check):
    its pytest exit status (1: killed), ``jobs`` mutants at a time. ``deselect``: test ids left
    out (e.g. a regression test of a fix made after the mutants were generated, which fails on
    the unmutated copy too). Saved beside the results as again.json."""
    work = WORK / name
    mutants = work / "mutants"
    for t in tests:  # the tests as they are now (the run may have copied older ones)
        (mutants / t).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / t, mutants / t)
    _, alive = collect(name, use_again=False)
    keys = [a.split(": ")[0] for a in alive
            if a.split(": ")[1] in ("survived", "no tests", "not checked")]
    saved = work / "again.json"
    out: dict[str, int] = json.loads(saved.read_text()) if saved.exists() else {}
    keys = [k for k in keys if out.get(k) not in (1, AGAIN_TIMEOUT_RC)  # killed earlier: stays
            and (not match or any(m in k for m in match))]
    args = [*tests, *(f"--deselect={d}" for d in deselect)]
    lock = threading.Lock()
    done = 0

    def one(key: str) -> None:
        nonlocal done
        env = {**os.environ, "MUTANT_UNDER_TEST": key}
        try:  # --pytest-in runs without the suite's per-test timeout: a hang is caught here
            rc = subprocess.call([sys.executable, str(Path(__file__).resolve()), "--pytest-in",
                                  name, "--", *args], env=env, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL, timeout=AGAIN_TIMEOUT_S)
        except subprocess.TimeoutExpired:  # killed by hanging (as mutmut counts a timeout)
            rc = AGAIN_TIMEOUT_RC
        with lock:
            out[key] = rc
            done += 1
            word = {1: "killed", AGAIN_TIMEOUT_RC: "t/o   "}.get(rc, "alive ")
            print(f"   [{done}/{len(keys)}] {word} {key}", flush=True)
            saved.write_text(json.dumps(out, indent=1))

    with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        list(pool.map(one, keys))
    return out


def quick(name: str, tests: Sequence[str], jobs: int, match: Sequence[str] = ()) -> None:
    """The mutants not tested yet (of the sample, if any) against ``tests`` only, ``jobs`` at a
    time, instead of mutmut's per-mutant selection: for a run that must end sooner (a fixed
    subset of the suite; the result is still a lower bound). Results go into mutmut's files."""
    work = WORK / name
    listing = work / "sample.txt"
    sample = set(listing.read_text().split()) if listing.exists() else None
    results = _results(work)
    keys = [k for k, v in sorted(results.items()) if v is None
            and selected(TARGETS[name], k) and (sample is None or k in sample)
            and (not match or any(m in k for m in match))]
    print(f"   {len(keys)} mutants against {' '.join(tests)}", flush=True)
    running: list[tuple[str, subprocess.Popen[bytes]]] = []
    done: dict[str, int] = {}
    pending = list(keys)
    while pending or running:
        while pending and len(running) < jobs:
            key = pending.pop(0)
            env = {**os.environ, "MUTANT_UNDER_TEST": key}
            running.append((key, subprocess.Popen(
                [sys.executable, str(Path(__file__).resolve()), "--pytest-in", name, "--",
                 *tests], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)))
        time.sleep(0.2)
        for key, proc in list(running):
            rc = proc.poll()
            if rc is not None:
                running.remove((key, proc))
                done[key] = 1 if rc == 1 else 0 if rc == 0 else rc
                print(f"   [{len(done)}/{len(keys)}] {'killed' if rc == 1 else 'alive '} {key}",
                      flush=True)
    for meta in sorted((work / "mutants").rglob("*.py.meta")):
        data = json.loads(meta.read_text())
        hit = {k: rc for k, rc in done.items() if k in data["exit_code_by_key"]}
        if hit:
            data["exit_code_by_key"].update(hit)
            meta.write_text(json.dumps(data, indent=4))


def run_one(name: str, jobs: int, only: Sequence[str], sample: int) -> int:
    """In this process (a child, in the working directory): mutmut run for ``name``, for the
    mutants not tested yet (of the sample, if any); ``only``: just these mutants, again."""
    target = TARGETS[name]
    work = WORK / name
    os.chdir(work)
    _import_setup(name)
    from mutmut.__main__ import cli

    _generate()
    if only:
        names = list(only)
    else:
        results = _results(work)
        if sample:
            chosen = choose_sample(name, sample)
            (work / "sample.txt").write_text("\n".join(chosen) + "\n")
        else:
            (work / "sample.txt").unlink(missing_ok=True)
            chosen = [k for k in results if selected(target, k)]
        names = [k for k in chosen if results.get(k) is None]
    print(f"   {len(names)} mutants to test", flush=True)
    if not names:
        return 0
    try:
        cli.main(["run", "--max-children", str(jobs), *names], prog_name="mutmut",
                 standalone_mode=False)
    except SystemExit as e:
        return int(e.code or 0)
    return 0


@dataclass
class Tally:
    killed: int = 0
    survived: int = 0
    timeout: int = 0
    no_tests: int = 0
    other: int = 0

    @property
    def total(self) -> int:
        return self.killed + self.survived + self.timeout + self.no_tests + self.other

    @property
    def score(self) -> float:
        return 100.0 * (self.killed + self.timeout) / self.total if self.total else 100.0


def selected(target: Target, key: str) -> bool:
    return not target.functions or any(
        fnmatch.fnmatchcase(key, f"{f}__mutmut_*") for f in target.functions)


def collect(name: str, use_again: bool = True) -> tuple[dict[str, Tally], list[str]]:
    """Per-module tallies and the names of the mutants not killed, from mutmut's result files
    (and, with ``use_again``, the kills of the last ``--again`` run)."""
    from mutmut.stats import status_by_exit_code

    again_file = WORK / name / "again.json"
    killed_again = ({k for k, rc in json.loads(again_file.read_text()).items()
                     if rc in (1, AGAIN_TIMEOUT_RC)}
                    if use_again and again_file.exists() else set())
    target = TARGETS[name]
    mutants = WORK / name / "mutants"
    listing = WORK / name / "sample.txt"
    sample = set(listing.read_text().split()) if listing.exists() else None
    modules: dict[str, Tally] = {}
    alive: list[str] = []
    for meta in sorted(mutants.rglob("*.py.meta")):
        module = str(meta.relative_to(mutants))[: -len(".py.meta")].replace(os.sep, ".")
        codes = _meta(meta)
        if not codes:
            continue
        for key, code in sorted(codes.items()):
            if not selected(target, key) or (sample is not None and key not in sample):
                continue
            tally = modules.setdefault(module, Tally())
            status = "killed" if key in killed_again else status_by_exit_code[code]
            if status == "killed":
                tally.killed += 1
            elif status == "timeout":
                tally.timeout += 1
            else:
                if status == "survived":
                    tally.survived += 1
                elif status == "no tests":
                    tally.no_tests += 1
                else:
                    tally.other += 1
                alive.append(f"{key}: {status}")
    return modules, alive


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The 95 % Wilson score interval of a proportion k/n, in percent."""
    if n == 0:
        return 0.0, 100.0
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return 100.0 * max(0.0, centre - half), 100.0 * min(1.0, centre + half)


def report(name: str, modules: dict[str, Tally], seconds: float) -> dict[str, object]:
    total = Tally()
    for t in modules.values():
        total.killed += t.killed
        total.survived += t.survived
        total.timeout += t.timeout
        total.no_tests += t.no_tests
        total.other += t.other
    print(f"\n== {name}: {TARGETS[name].why} ({seconds:.0f} s)")
    print(f"{'module':44} {'killed':>6} {'surv.':>6} {'t/o':>4} {'none':>5} {'other':>5} "
          f"{'score':>6}")
    for module, t in sorted(modules.items()):
        print(f"{module:44} {t.killed:6} {t.survived:6} {t.timeout:4} {t.no_tests:5} "
              f"{t.other:5} {t.score:5.1f}%")
    print(f"{'total':44} {total.killed:6} {total.survived:6} {total.timeout:4} "
          f"{total.no_tests:5} {total.other:5} {total.score:5.1f}%")
    lo, hi = wilson(total.killed + total.timeout, total.total)
    sampled = (WORK / name / "sample.txt").exists()
    if sampled:
        print(f"(a random sample of the mutants: the score's 95 % interval is {lo:.1f}-{hi:.1f} %)")
    return {"target": name, "seconds": round(seconds, 1), "score": round(total.score, 2),
            "sampled": sampled, "interval_95": [round(lo, 1), round(hi, 1)],
            "modules": {m: {**vars(t), "score": round(t.score, 2)} for m, t in modules.items()}}


def main(argv: Sequence[str] | None = None) -> int:
    args_in = list(sys.argv[1:] if argv is None else argv)
    if args_in[:1] == ["--pytest-in"]:  # internal: --pytest-in TARGET -- PYTEST-ARGS
        return pytest_in(args_in[1], [a for a in args_in[2:] if a != "--"])
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="targets:\n" + "\n".join(
                                         f"  {n:9} {t.why}; tests: {' '.join(t.tests)}"
                                         for n, t in TARGETS.items()))
    parser.add_argument("target", nargs="?", default="all", choices=[*TARGETS, "all"])
    parser.add_argument("--jobs", type=int, default=2, help="mutants tested at once (default 2)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON last")
    parser.add_argument("--survivors", action="store_true",
                        help="list every mutant not killed (see one: mutmut show NAME)")
    parser.add_argument("--report-only", action="store_true",
                        help="tally the last run's results without running anything")
    parser.add_argument("--again", nargs="+", metavar="TEST",
                        help="re-test the last run's mutants not killed against these test "
                             "files only (new tests: a quick check, no full run); the report "
                             "then shows the score before and after")
    parser.add_argument("--deselect", action="append", default=[], metavar="TEST_ID",
                        help="with --again: leave this test out (repeatable), e.g. a regression "
                             "test of a fix made after the mutants were generated")
    parser.add_argument("--quick", nargs="+", metavar="TEST",
                        help="test the mutants not tested yet against these test files only "
                             "(--jobs at a time), not mutmut's per-mutant selection")
    parser.add_argument("--match", action="append", default=[], metavar="TEXT",
                        help="with --again / --quick: only the mutants whose name contains TEXT "
                             "(repeatable), e.g. a module")
    parser.add_argument("--sample", type=int, default=0, metavar="N",
                        help="test a fixed random sample of N mutants per module (0: all); "
                             "the score is then an estimate, with its 95%% interval")
    parser.add_argument("--resume", action="store_true",
                        help="keep the working directory and its results: test only the "
                             "mutants not tested yet")
    parser.add_argument("--run-one", help=argparse.SUPPRESS)
    parser.add_argument("--only-file", help=argparse.SUPPRESS)
    args = parser.parse_args(args_in)
    if args.run_one:
        only = Path(args.only_file).read_text().split() if args.only_file else []
        return run_one(args.run_one, args.jobs, only, args.sample)
    names = list(TARGETS) if args.target == "all" else [args.target]
    results: list[dict[str, object]] = []
    status = 0
    for name in names:
        seconds = 0.0
        start = time.monotonic()
        if args.quick:
            print(f"== {name}: the mutants not tested yet, against {' '.join(args.quick)}",
                  flush=True)
            quick(name, args.quick, args.jobs, args.match)
        elif args.again:
            print(f"== {name}: the mutants left alive, against {' '.join(args.again)}",
                  flush=True)
            again(name, args.again, args.match, args.deselect, args.jobs)
        elif not args.report_only:
            if not (args.resume and (WORK / name / "mutants").is_dir()):
                prepare(name, TARGETS[name])
                (WORK / name / "again.json").unlink(missing_ok=True)
            print(f"== {name}: mutating {' '.join(TARGETS[name].mutate)}", flush=True)
            rc = subprocess.call([sys.executable, str(Path(__file__).resolve()),
                                  "--run-one", name, "--jobs", str(args.jobs),
                                  "--sample", str(args.sample)], cwd=REPO)
            if rc:
                print(f"mutmut failed for {name} (exit status {rc})", file=sys.stderr)
                status = 1
                continue
        seconds = time.monotonic() - start
        modules, alive = collect(name, use_again=False)
        result = report(name, modules, seconds)
        if (WORK / name / "again.json").exists():
            modules, alive = collect(name)
            print("\nwith the tests given to --again as well:")
            result = {"before": result, "after": report(name, modules, seconds)}
        results.append(result)
        if args.survivors:
            print("\n".join(f"  {a}" for a in alive))
    if args.json:
        print(json.dumps(results, indent=2))
    return status


if __name__ == "__main__":
    sys.exit(main())
