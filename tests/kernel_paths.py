"""ONNX Runtime's CPU kernel paths other than this machine's, emulated with qemu-user.

ONNX Runtime picks its integer kernels by CPU features, so a test that runs on one machine only
checks one path. These run tests/ort_runner.py on another path:

* ``x86-avx2``: this venv's Python under ``qemu-x86_64 -cpu Haswell-noTSX`` (AVX2, no
  AVX-512, VNNI or AMX: the u8 x s8 kernels multiply with VPMADDUBSW);
* ``arm64-neon``, ``arm64-dotprod``, ``arm64-i8mm``: an aarch64 Python with numpy and
  onnxruntime (``../shared/tools/arm64-python``, root only) on a Cortex-A72 (NEON only), a
  Cortex-A76 (NEON + dot product) and qemu's ``max`` CPU (+ i8mm, SVE).

Emulated runs are for exactness and drift, never for speed.
"""

from __future__ import annotations

import functools
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
RUNNER = Path(__file__).with_name("ort_runner.py")
ARM64_TOOL = Path(
    os.environ.get("EDGEDRIVE_ARM64_PYTHON", REPO.parent / "shared/tools/arm64-python")
)
ARM64_ROOT = Path(os.environ.get("ARM64_ROOT", "/tmp/arm64-python"))
PATHS = ("x86-avx2", "arm64-neon", "arm64-dotprod", "arm64-i8mm")
_ARM_CPUS = {"arm64-neon": "cortex-a72", "arm64-dotprod": "cortex-a76", "arm64-i8mm": "max"}
# ONNX Runtime reads /proc/cpuinfo as well as the emulated CPU's hwcaps: describe each CPU.
_ARM_FEATURES = {
    "arm64-neon": ("0xd08", "fp asimd evtstrm aes pmull sha1 sha2 crc32 cpuid"),
    "arm64-dotprod": (
        "0xd0b",
        "fp asimd evtstrm aes pmull sha1 sha2 crc32 atomics fphp asimdhp cpuid asimdrdm lrcpc "
        "dcpop asimddp",
    ),
    "arm64-i8mm": (
        "0xd49",
        "fp asimd evtstrm aes pmull sha1 sha2 crc32 atomics fphp asimdhp cpuid asimdrdm lrcpc "
        "dcpop asimddp sve i8mm",
    ),
}
_X86_FLAGS = "fpu sse sse2 ssse3 sse4_1 sse4_2 popcnt avx f16c fma bmi1 bmi2 avx2 movbe"
SETUP_TIMEOUT_S = 900
RUN_TIMEOUT_S = 600


def _qemu_x86() -> str | None:
    return shutil.which("qemu-x86_64-static") or shutil.which("qemu-x86_64")


@functools.cache
def unavailable(path: str) -> str | None:
    """Why ``path`` cannot run here, or None when it can (sets the ARM64 Python up once)."""
    if path not in PATHS:
        raise ValueError(f"kernel path: expected one of {PATHS}, got {path!r}")
    if path == "x86-avx2":
        if platform.machine() != "x86_64":
            return "emulating an x86 CPU needs an x86_64 machine"
        if _qemu_x86() is None:
            return "qemu-user is not installed (apt-get install qemu-user-static)"
        return None
    if os.geteuid() != 0:
        return "the emulated ARM64 Python needs root (unshare -m, mount, apt-get)"
    if not ARM64_TOOL.is_file():
        return f"{ARM64_TOOL} not found (set EDGEDRIVE_ARM64_PYTHON)"
    try:
        subprocess.run(
            [str(ARM64_TOOL), "-c", "import numpy, onnxruntime"],
            check=True,
            capture_output=True,
            timeout=SETUP_TIMEOUT_S,
            env={**os.environ, "ARM64_ROOT": str(ARM64_ROOT)},
        )
    except (OSError, subprocess.SubprocessError) as err:
        tail = getattr(err, "stderr", b"") or b""
        return f"the ARM64 Python could not be set up: {err} {tail[-300:].decode(errors='replace')}"
    return None


def _command(path: str, args: list[str], work: Path) -> tuple[list[str], dict[str, str]]:
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    cpuinfo = work / "cpuinfo"
    if path == "x86-avx2":
        qemu = [_qemu_x86() or "qemu-x86_64", "-cpu", "Haswell-noTSX", sys.executable, *args]
        if os.geteuid() != 0:
            return qemu, env
        # qemu-user passes the host's /proc/cpuinfo through: describe the emulated CPU there,
        # so that the self-check names the CPU it ran on.
        cpuinfo.write_text(
            "".join(
                f"processor\t: {i}\nmodel name\t: Haswell (emulated)\nflags\t\t: {_X86_FLAGS}\n\n"
                for i in range(2)
            )
        )
        script = 'mount --bind "$0" /proc/cpuinfo && exec "$@"'
        return ["unshare", "-m", "bash", "-c", script, str(cpuinfo), *qemu], env
    part, features = _ARM_FEATURES[path]
    cpuinfo.write_text(
        "".join(
            f"processor\t: {i}\nBogoMIPS\t: 108.00\nFeatures\t: {features}\n"
            f"CPU implementer\t: 0x41\nCPU architecture: 8\nCPU variant\t: 0x3\n"
            f"CPU part\t: {part}\nCPU revision\t: 1\n\n"
            for i in range(2)
        )
    )
    env.update(QEMU_CPU=_ARM_CPUS[path], PYTHONPATH=f"{ARM64_ROOT / 'site'}:{REPO / 'src'}")
    script = (
        'mount --bind "$0" /proc/cpuinfo && exec qemu-aarch64-static -L "$1/root" '
        '"$1/root/usr/bin/python3.11" "${@:2}"'
    )
    return ["unshare", "-m", "bash", "-c", script, str(cpuinfo), str(ARM64_ROOT), *args], env


def run_models(path: str, inputs: dict[Path, np.ndarray]) -> dict[str, np.ndarray]:
    """Run each model file on its (N, ...) float32 inputs on kernel ``path``.

    Returns (N, K) outputs by file name, plus ``"<name>.selfcheck"`` (a JSON string of
    :class:`~edgedrive.perception.selfcheck.SelfCheckResult`) for models that carry one.
    """
    reason = unavailable(path)
    if reason is not None:
        raise RuntimeError(f"kernel path {path}: {reason}")
    names = {p.name for p in inputs}
    if len(names) != len(inputs):
        raise ValueError("run_models: model file names must be unique")
    with tempfile.TemporaryDirectory(prefix=f"edgedrive-{path}-") as td:
        work = Path(td)
        np.savez(work / "in.npz", **{p.name: np.asarray(x, np.float32) for p, x in inputs.items()})
        args = [str(RUNNER), str(work / "in.npz"), str(work / "out.npz"), *map(str, inputs)]
        cmd, env = _command(path, args, work)
        done = subprocess.run(cmd, env=env, capture_output=True, timeout=RUN_TIMEOUT_S)
        if done.returncode != 0:
            raise RuntimeError(
                f"kernel path {path}: the runner exited {done.returncode}: "
                f"{done.stderr[-2000:].decode(errors='replace')}"
            )
        with np.load(work / "out.npz", allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
