"""``acldss demo`` in a subprocess for tests: on free ports, with a temporary demo folder
and a separate (temporary) real data folder, its stdout read line by line as it comes."""

from __future__ import annotations

import queue
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from service import Service, environment, free_port

PASSWORD_LINE = re.compile(r"log in at (\S+) as (\S+) with the password (\S+)  \(shown this once")
READY_LINE = "demo: ready:"
SEEDED_WITHIN_S = 1200  # two calibrations of whole examinations and two plans on a loaded 2-core machine


@dataclass
class Demo:
    """One ``acldss demo`` process and what it has printed so far."""

    service: Service
    folder: Path
    process: subprocess.Popen
    stderr: Path
    lines: list[str] = field(default_factory=list)
    _incoming: queue.Queue = field(default_factory=queue.Queue)

    def wait_for(self, wanted, timeout_s: float) -> str:
        """The first printed line (from the start) that ``wanted`` (a string it contains, or
        a compiled pattern) matches; an error when the process ends or time runs out."""
        match = (lambda line: wanted.search(line)) if isinstance(wanted, re.Pattern) else (lambda line: wanted in line)
        seen = 0
        deadline = time.monotonic() + timeout_s
        while True:
            for line in self.lines[seen:]:
                if match(line):
                    return line
            seen = len(self.lines)
            left = deadline - time.monotonic()
            assert left > 0, f"never printed {wanted!r}; printed:\n" + "\n".join(self.lines) + self.errors()
            try:
                line = self._incoming.get(timeout=min(left, 5.0))
            except queue.Empty:
                continue
            assert line is not None, (f"demo exited ({self.process.wait()}) before {wanted!r}:\n" + "\n".join(self.lines)
                                      + self.errors())
            self.lines.append(line)

    def errors(self) -> str:
        """The end of what the demo wrote to stderr (the service's log), for a failure's message."""
        text = self.stderr.read_text(errors="replace") if self.stderr.exists() else ""
        return "\nstderr, last lines:\n" + "\n".join(text.splitlines()[-30:])

    def password(self, timeout_s: float = 120) -> str:
        return PASSWORD_LINE.search(self.wait_for(PASSWORD_LINE, timeout_s)).group(3)

    def stop(self) -> None:
        self.service.kill(self.process, signal.SIGTERM)


def start_demo(service: Service, folder: Path, *options: str) -> Demo:
    """``acldss demo`` on ``service``'s ports (and environment, whose data folder stays the
    "real" one) with ``folder`` as the demo's, reading its stdout in a thread."""
    stderr = folder.with_name(f"{folder.name}-stderr.log")
    with stderr.open("a") as log:
        process = subprocess.Popen([sys.executable, "-m", "acldss.cli", "demo", "--data-dir", str(folder),
                                    "--port", str(service.port), "--viewer-port", str(service.viewer_port),
                                    "--workers", "2", "--api-workers", "1", *options],
                                   env=service.env, stdout=subprocess.PIPE, stderr=log, text=True,
                                   start_new_session=True)
    service.processes.append(process)
    demo = Demo(service, folder, process, stderr)

    def read():
        for line in process.stdout:
            demo._incoming.put(line.rstrip("\n"))
        demo._incoming.put(None)

    threading.Thread(target=read, daemon=True).start()
    return demo


def demo_service(real_data: Path) -> Service:
    """A Service (ports, environment, stopping) whose own data folder is ``real_data``."""
    return Service(environment(real_data, "sqlite"), free_port())
