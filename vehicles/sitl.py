"""Starting and stopping the real autopilot firmware in software-in-the-loop: ArduPilot Copter SITL
(``arducopter``) and PX4 SITL (``bin/px4`` with its ``etc/`` ROMFS), each as its own process in a
temporary working directory, on an instance number whose ports are free, stopped by PID.

Used by the test suite (``pytest -m sitl``) and by the dry-run commands that fly a mission against
the real firmware. Ports, as each firmware assigns them for instance ``i``:

- ArduPilot: MAVLink on TCP ``5760 + 10 i`` (SERIAL0), ``5762 + 10 i``, ``5763 + 10 i``; with
  ``--model JSON:HOST`` it sends its servo outputs to UDP ``9002 + 10 i``.
- PX4: the onboard (API) link sends from UDP ``14580 + i`` to ``127.0.0.1:14540 + i``; the ground
  station link listens on UDP ``18570 + i``; without SIH (``simulator="none"``, e.g. the airframe
  10016 ``none_iris``) it connects to an external simulator on TCP ``4560 + i``.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType

ARDUPILOT_ENV = "AEROMANIP_ARDUPILOT_SITL"
"""Environment variable with the path of an ``arducopter`` SITL binary."""
PX4_ENV = "AEROMANIP_PX4_SITL"
"""Environment variable with the PX4 SITL folder (``bin/px4`` and ``etc/``)."""

ARDUPILOT_HOME = (-35.363261, 149.165230, 584.0, 353.0)
"""ArduPilot's test field (CMAC): latitude, longitude [deg], altitude [m], heading [deg]."""

ARDUPILOT_PORTS: tuple[tuple[int, int], ...] = ((5760, socket.SOCK_STREAM), (5762, socket.SOCK_STREAM),
                                                (5763, socket.SOCK_STREAM), (9002, socket.SOCK_DGRAM))
"""(base port, kind) of an ArduPilot instance; instance ``i`` adds ``10 i``."""
PX4_PORTS: tuple[tuple[int, int], ...] = ((14540, socket.SOCK_DGRAM), (14580, socket.SOCK_DGRAM),
                                          (18570, socket.SOCK_DGRAM), (4560, socket.SOCK_STREAM))
"""(base port, kind) of a PX4 instance; instance ``i`` adds ``i``."""


class SitlError(RuntimeError):
    """The firmware could not be started (one line: what, and where its console log is)."""


def _port_free(port: int, kind: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_instance(ports_of: Sequence[tuple[int, int]], stride: int, first: int = 1, last: int = 60) -> int:
    """The lowest instance number ``i`` in [first, last] for which every (base port, socket kind)
    of ``ports_of`` is free at ``base + stride * i``."""
    for i in range(first, last + 1):
        if all(_port_free(base + stride * i, kind) for base, kind in ports_of):
            return i
    raise SitlError(f"no free SITL instance between {first} and {last} (all their ports are in use)")


@dataclass
class FirmwareProcess:
    """A running firmware: its process, working directory, console log and the MAVLink URL our
    backends connect to. :meth:`stop` ends it (SIGTERM to its process group, then SIGKILL) and
    removes the working directory unless ``keep``."""

    name: str
    process: subprocess.Popen[bytes]
    workdir: Path
    console: Path
    mavlink_url: str
    instance: int
    keep: bool = False
    extra: dict[str, str] = field(default_factory=dict)

    @property
    def pid(self) -> int:
        return self.process.pid

    def console_text(self) -> str:
        try:
            return self.console.read_text(errors="replace")
        except OSError:
            return ""

    def wait_console(self, text: str, timeout_s: float) -> bool:
        """Wait (host seconds) until ``text`` appears in the console; False on timeout or exit."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if text in self.console_text():
                return True
            if self.process.poll() is not None:
                return False
            time.sleep(0.1)
        return False

    def stop(self) -> None:
        if self.process.poll() is None:
            try:
                os.killpg(self.process.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(10)
        if not self.keep:
            shutil.rmtree(self.workdir, ignore_errors=True)

    def __enter__(self) -> FirmwareProcess:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()


def free_ardupilot_instance() -> int:
    """An ArduPilot instance number whose ports are all free."""
    return free_instance(ARDUPILOT_PORTS, 10)


def free_px4_instance() -> int:
    """A PX4 instance number whose ports are all free."""
    return free_instance(PX4_PORTS, 1, first=1)


def _workdir(prefix: str, workdir: str | os.PathLike[str] | None) -> Path:
    if workdir is not None:
        path = Path(workdir)
        path.mkdir(parents=True, exist_ok=True)
        return path
    return Path(tempfile.mkdtemp(prefix=prefix))


def _write_params(path: Path, params: Mapping[str, float]) -> None:
    path.write_text("".join(f"{k} {v:.10g}\n" for k, v in params.items()), encoding="ascii")


def start_ardupilot(
    binary: str | os.PathLike[str],
    *,
    model: str = "+",
    speedup: float = 1.0,
    defaults: Sequence[str | os.PathLike[str]] = (),
    params: Mapping[str, float] | None = None,
    home: tuple[float, float, float, float] = ARDUPILOT_HOME,
    instance: int | None = None,
    workdir: str | os.PathLike[str] | None = None,
    keep: bool = False,
    wait_for_connection: bool = True,
) -> FirmwareProcess:
    """Start ArduPilot Copter SITL: ``--model`` (``+``, ``X``, or ``JSON:HOST`` for external physics),
    ``--speedup``, parameter defaults files (e.g. the build's ``copter.parm``) then ``params`` on
    top, the ``home`` (lat, lon, alt, heading). Returns once the process runs; its MAVLink URL is
    ``tcp:127.0.0.1:5760+10i``; it waits for that connection before it boots the vehicle unless
    ``wait_for_connection`` is False (SERIAL0 then accepts a connection at any time)."""
    exe = Path(binary)
    if not exe.is_file() or not os.access(exe, os.X_OK):
        raise SitlError(f"{exe}: not an executable ArduPilot SITL binary (arducopter)")
    if instance is None:
        instance = free_ardupilot_instance()
    wd = _workdir("aeromanip-ardupilot-", workdir)
    files = [str(Path(d).resolve()) for d in defaults]
    if params:
        extra = wd / "aeromanip.parm"
        _write_params(extra, params)
        files.append(str(extra))
    cmd = [str(exe.resolve()), "--model", model, "--speedup", f"{speedup:g}", "-I", str(instance),
           "--home", ",".join(f"{x:.10g}" for x in home)]
    if files:
        cmd += ["--defaults", ",".join(files)]
    if not wait_for_connection:
        cmd += ["--serial0", "tcp:0"]
    console = wd / "console.log"
    with open(console, "wb") as out:
        proc = subprocess.Popen(cmd, cwd=wd, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    return FirmwareProcess("ardupilot", proc, wd, console, f"tcp:127.0.0.1:{5760 + 10 * instance}", instance, keep,
                           {"json_port": str(9002 + 10 * instance)})


def px4_bin_farm(px4_root: str | os.PathLike[str], into: Path) -> Path:
    """A ``bin/`` for PX4 in ``into``: ``px4`` and every ``px4-<module>`` command linked to it.

    PX4's startup script calls its modules as ``px4-<module>`` through PATH; in a copied build
    those links may have become small text files naming ``px4``, which the shell cannot run."""
    src = Path(px4_root) / "bin"
    exe = src / "px4"
    if not exe.is_file() or not os.access(exe, os.X_OK):
        raise SitlError(f"{px4_root}: not a PX4 SITL folder (expected an executable bin/px4 and etc/)")
    dst = into / "bin"
    dst.mkdir(parents=True, exist_ok=True)
    (dst / "px4").symlink_to(exe.resolve())
    for f in sorted(src.iterdir()):
        if not f.name.startswith("px4-") or (dst / f.name).exists():
            continue
        if f.is_symlink() or f.read_bytes().strip() == b"px4":
            (dst / f.name).symlink_to("px4")
        else:  # a script (px4-alias.sh)
            shutil.copy(f, dst / f.name)
    return dst


def start_px4(
    px4_root: str | os.PathLike[str],
    *,
    autostart: int = 10040,
    simulator: str = "sihsim",
    model: str = "sihsim_quadx",
    speed_factor: float = 1.0,
    env: Mapping[str, str] | None = None,
    params: Mapping[str, float] | None = None,
    instance: int | None = None,
    workdir: str | os.PathLike[str] | None = None,
    keep: bool = False,
) -> FirmwareProcess:
    """Start PX4 SITL from its folder (``bin/px4``, ``etc/``): the airframe ``autostart`` (10040:
    SIH quadx, PX4's own physics; 10016 ``none_iris`` with ``simulator="none"``,
    ``model="none_iris"`` for an external simulator on TCP ``4560+i``),
    ``PX4_SIM_SPEED_FACTOR = speed_factor``, ``params`` set at boot (``PX4_PARAM_<NAME>``, applied by
    the startup script after the airframe's defaults), with a fresh parameter store in its working
    directory. Its MAVLink URL for us is ``udpin:127.0.0.1:14540+i`` (the onboard link); wait for
    ``Ready for takeoff`` in the console before arming."""
    root = Path(px4_root).resolve()
    if not (root / "etc").is_dir():
        raise SitlError(f"{root}: not a PX4 SITL folder (expected bin/px4 and etc/)")
    if instance is None:
        instance = free_px4_instance()
    wd = _workdir("aeromanip-px4-", workdir)
    bindir = px4_bin_farm(root, wd / "farm")
    full_env = dict(os.environ)
    full_env.update(PX4_SYS_AUTOSTART=str(autostart), PX4_SIMULATOR=simulator, PX4_SIM_MODEL=model,
                    PX4_SIM_SPEED_FACTOR=f"{speed_factor:g}")
    full_env["PATH"] = f"{bindir}{os.pathsep}{full_env.get('PATH', '')}"
    if env:
        full_env.update(env)
    for name, value in (params or {}).items():
        full_env[f"PX4_PARAM_{name}"] = f"{value:.10g}"
    console = wd / "console.log"
    run = wd / "run"
    run.mkdir(exist_ok=True)
    cmd = [str(bindir / "px4"), "-d", "-i", str(instance), "-w", str(run), "-s", "etc/init.d-posix/rcS",
           str(root / "etc")]
    with open(console, "wb") as out:
        proc = subprocess.Popen(cmd, cwd=run, env=full_env, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)
    return FirmwareProcess("px4", proc, wd, console, f"udpin:127.0.0.1:{14540 + instance}", instance, keep,
                           {"gcs_port": str(18570 + instance), "simulator_port": str(4560 + instance)})
