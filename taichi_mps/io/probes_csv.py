"""probes.csv: one row per output interval, rewritten atomically at every flush."""
import io
import math

from .atomic import write_text

BASE_COLUMNS = ("t", "step", "dt", "cg_iterations", "cg_residual", "n_fluid", "n_removed")


class ProbeTable:
    def __init__(self, path, probe_names):
        self.path = path
        self.columns = list(BASE_COLUMNS) + list(probe_names)
        self.rows = []

    def add(self, row: dict):
        self.rows.append([row[c] for c in self.columns])

    def extend_from(self, rows):
        self.rows.extend(rows)

    def text(self) -> str:
        out = io.StringIO()
        out.write(",".join(self.columns) + "\n")
        for r in self.rows:
            out.write(",".join(_fmt(v) for v in r) + "\n")
        return out.getvalue()

    def flush(self):
        write_text(self.path, self.text())


def _fmt(v):
    if isinstance(v, (int,)) and not isinstance(v, bool):
        return str(v)
    v = float(v)
    return "nan" if math.isnan(v) else repr(v)


def read(path):
    """probes.csv as {column: list of floats} (for tests, plots and resume)."""
    with open(path) as fh:
        head = fh.readline().strip().split(",")
        cols = {h: [] for h in head}
        for line in fh:
            for h, v in zip(head, line.strip().split(",")):
                cols[h].append(float(v))
    return cols
