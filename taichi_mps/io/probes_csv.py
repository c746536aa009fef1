"""probes.csv: one row per output interval, rewritten atomically at every flush; written and
read through the csv module (a column name with a comma or a quote stays one column)."""
import csv
import io
import math

from .atomic import write_text

BASE_COLUMNS = ("t", "step", "dt", "cg_iterations", "cg_residual", "n_fluid", "n_removed")
# written for every run after the base columns (taichi_mps.scene.energy): the energy budget
# and particle-quality figures
DIAGNOSTIC_COLUMNS = ("E_kinetic", "E_potential", "E_removed", "W_solids", "E_change", "energy_growth", "speed_ratio",
                      "close_fraction", "surface_fraction", "spray_fraction")
RESERVED = BASE_COLUMNS + DIAGNOSTIC_COLUMNS


class ProbeTable:
    def __init__(self, path, probe_names):
        self.path = path
        self.columns = list(BASE_COLUMNS) + list(DIAGNOSTIC_COLUMNS) + list(probe_names)
        self.rows = []

    def add(self, row: dict):
        self.rows.append([row[c] for c in self.columns])

    def extend_from(self, rows):
        self.rows.extend(rows)

    def times(self):
        return [r[0] for r in self.rows]

    def text(self) -> str:
        out = io.StringIO()
        w = csv.writer(out, lineterminator="\n")
        w.writerow(self.columns)
        w.writerows([_fmt(v) for v in r] for r in self.rows)
        return out.getvalue()

    def flush(self):
        write_text(self.path, self.text())


def _fmt(v):
    if isinstance(v, (int,)) and not isinstance(v, bool):
        return str(v)
    v = float(v)
    return "nan" if math.isnan(v) else repr(v)


class CSVError(ValueError):
    """A probes.csv that cannot be read (the message names the file and the line)."""


def _value(text):
    # integer columns (step, counts) stay integers, so a resumed file keeps "5", not "5.0"
    try:
        return int(text)
    except ValueError:
        return float(text)


def read(path):
    """probes.csv as {column: list of numbers} (for tests, plots and resume); raises
    :class:`CSVError` on a malformed row."""
    with open(path, newline="") as fh:
        rows = csv.reader(fh)
        try:
            head = next(rows, [])
            if not head or not head[0]:
                raise CSVError(f"{path}: empty file (no header)")
            cols = {h: [] for h in head}
            for parts in rows:
                lineno = rows.line_num
                if len(parts) != len(head):
                    raise CSVError(f"{path}, line {lineno}: {len(parts)} values, expected {len(head)}")
                try:
                    vals = [_value(v.strip()) for v in parts]
                except ValueError:
                    raise CSVError(f"{path}, line {lineno}: not a number in {','.join(parts)[:80]!r}") from None
                for h, v in zip(head, vals):
                    cols[h].append(v)
        except csv.Error as exc:
            raise CSVError(f"{path}, line {rows.line_num}: {exc}") from None
    return cols
