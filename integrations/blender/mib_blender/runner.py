# SPDX-License-Identifier: MIT OR Apache-2.0
"""Running ``mib fill`` as a child process that Blender polls, and reading what it said.

On Linux and macOS mib's standard error is a pseudo-terminal, so mib draws its progress bar
(``… 3/5 steps``) and the add-on can show the real step count in the status bar; elsewhere (or if
no pseudo-terminal can be opened) the status bar shows the elapsed time. mib's last line on
failure (``error: …``) is the message the add-on reports.
"""

import os
import re
import shutil
import subprocess
import time

_ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
_STEPS = re.compile(r"(\d+)/(\d+) steps")


class MibNotFound(Exception):
    """No mib binary where the preferences say or on PATH."""


def find_mib(configured):
    """The mib executable: the configured path if set, else ``mib`` on PATH."""
    if configured:
        path = os.path.expanduser(configured)
        if os.path.isfile(path) and os.access(path, os.X_OK):
            return path
        raise MibNotFound(
            f"mib not found at {configured} (the path set in the add-on's preferences)"
        )
    found = shutil.which("mib")
    if found is None:
        raise MibNotFound(
            "mib not found on PATH: install it with "
            "`cargo install --path crates/mib-cli --profile dist` "
            "or set its path in the add-on's preferences"
        )
    return found


def fill_command(mib, source, output, keyframes, options):
    """The ``mib fill`` command line (a list) for the options of the operator."""
    cmd = [mib, "fill", source, "-o", output, "--keyframes", keyframes, "--json", "--force"]
    if options.get("model"):
        cmd += ["--model", options["model"]]
    if options.get("steps"):
        cmd += ["--sampler", "ddim", "--steps", str(options["steps"])]
    cmd += ["--seed", str(options.get("seed", 0))]
    cmd += ["--cleanup", "feet" if options.get("cleanup", True) else "none"]
    if options.get("joint_map"):
        cmd += ["--joint-map", options["joint_map"]]
    if options.get("any_gap"):
        cmd += ["--any-gap"]
    return cmd


class Run:
    """One ``mib fill`` child process, polled with :meth:`poll` until it returns a result."""

    def __init__(self, cmd):
        self.cmd = cmd
        self.started = time.monotonic()
        self.step = None
        self.steps = None
        self._err = b""
        self._master = None
        stderr = subprocess.PIPE
        slave = None
        try:
            import fcntl
            import pty
            import struct
            import termios

            self._master, slave = pty.openpty()
            # A terminal with a width, or the progress bar has nowhere to go.
            fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 160, 0, 0))
            os.set_blocking(self._master, False)
            stderr = slave
        except (ImportError, OSError):
            self._master = None
        try:
            self.proc = subprocess.Popen(
                cmd,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=stderr,
            )
        finally:
            if slave is not None:
                os.close(slave)

    def _drain(self):
        if self._master is None:
            return
        while True:
            try:
                chunk = os.read(self._master, 65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                # EIO: the child closed its end.
                return
            if not chunk:
                return
            self._err += chunk
            text = _ANSI.sub("", chunk.decode("utf-8", "replace"))
            found = _STEPS.findall(text)
            if found:
                self.step, self.steps = (int(x) for x in found[-1])

    def elapsed(self):
        return time.monotonic() - self.started

    def status(self):
        """A line for the status bar."""
        text = f"mib: filling… {self.elapsed():.1f} s"
        if self.steps:
            text += f" · step {self.step}/{self.steps}"
        return text + " (Esc cancels)"

    def poll(self):
        """None while mib runs; then (exit code, stdout text, last error line or '')."""
        self._drain()
        if self.proc.poll() is None:
            return None
        out = self.proc.stdout.read().decode("utf-8", "replace")
        if self._master is None:
            self._err += self.proc.stderr.read()
        else:
            self._drain()
            os.close(self._master)
            self._master = None
        return self.proc.returncode, out, error_line(self._err)

    def wait(self, on_progress=None):
        """Blocks until mib ends (polling), calling `on_progress(run)` now and then."""
        while True:
            result = self.poll()
            if result is not None:
                return result
            if on_progress is not None:
                on_progress(self)
            time.sleep(0.05)

    def cancel(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        if self._master is not None:
            os.close(self._master)
            self._master = None


def error_line(raw):
    """mib's one-line error from its standard error (bytes), without the ``error:`` prefix."""
    text = _ANSI.sub("", raw.decode("utf-8", "replace")).replace("\r", "\n")
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    for ln in reversed(lines):
        if ln.startswith("error:"):
            return ln[len("error:") :].strip()
    return lines[-1] if lines else ""
