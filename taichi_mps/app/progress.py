"""Progress display of a run: a rich bar on a terminal, a plain line every 5% otherwise."""
import time as _time


class Progress:
    def __init__(self, sim, name, end_time, particles, quiet, stream):
        self.sim = sim
        self.name = name
        self.end_time = end_time
        self.particles = particles
        self.quiet = quiet
        self.stream = stream
        self.tty = hasattr(stream, "isatty") and stream.isatty()
        self.t0 = _time.perf_counter()
        self.steps0 = sim.steps
        self.next_line = 0.0
        self.bar = None
        if not quiet and self.tty:
            from rich.console import Console
            from rich.progress import BarColumn, Progress as Bar, TextColumn, TimeRemainingColumn

            self.bar = Bar(TextColumn("{task.description}"), BarColumn(),
                           TextColumn("t={task.completed:.4g}/{task.total:.4g} s"),
                           TextColumn("{task.fields[info]}"), TimeRemainingColumn(),
                           console=Console(file=stream), transient=False)
            self.task = self.bar.add_task(name, total=end_time, info="")
            self.bar.start()

    def _info(self):
        sim = self.sim
        el = max(_time.perf_counter() - self.t0, 1e-9)
        rate = self.particles * (sim.steps - self.steps0) / el
        it = sim.last.solve.iterations if sim.last else 0
        dt = sim.last.dt if sim.last else 0.0
        return f"step {sim.steps} dt={dt:.3g} cg={it} removed={sim.removed} {rate / 1e3:.0f}k p-steps/s"

    def update(self):
        if self.quiet:
            return
        t = self.sim.time
        if self.bar is not None:
            self.bar.update(self.task, completed=t, info=self._info())
        elif t >= self.next_line - 1e-12:
            self.next_line = t + 0.05 * self.end_time
            el = _time.perf_counter() - self.t0
            print(f"[{self.name}] t={t:.4g}/{self.end_time:.4g} s {self._info()} "
                  f"wall {el:.1f}s", file=self.stream, flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.stop()
