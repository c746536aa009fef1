"""forces.csv: the loads on the named solids, one row per solid per output interval,
rewritten atomically at every flush.

Columns: ``t, name, Fx, Fy[, Fz], Mx, My, Mz`` in 3D, ``t, name, Fx, Fy, Mz`` in 2D (N and
N m; per metre of depth in 2D).  Written and read through the csv module.
"""
import csv
import io
import math

from .atomic import write_text
from .probes_csv import CSVError


class ForceTable:
    def __init__(self, path, value_columns):
        self.path = path
        self.columns = ["t", "name"] + list(value_columns)
        self.rows = []

    def add(self, t, name, values):
        self.rows.append([float(t), name] + [float(v) for v in values])

    def keep_until(self, rows, time):
        """Adopt the rows of an earlier file (:func:`read_rows`) up to ``time`` (resume)."""
        self.rows.extend(r for r in rows if r[0] <= time + 1e-12)

    def text(self) -> str:
        out = io.StringIO()
        w = csv.writer(out, lineterminator="\n")
        w.writerow(self.columns)
        w.writerows([repr(r[0]), r[1]] + ["nan" if math.isnan(v) else repr(v) for v in r[2:]] for r in self.rows)
        return out.getvalue()

    def flush(self):
        write_text(self.path, self.text())


def read_rows(path):
    """(header, rows) of a forces.csv, each row [t, name, values...]; raises :class:`CSVError`."""
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        try:
            head = next(reader, [])
            if head[:2] != ["t", "name"]:
                raise CSVError(f"{path}: not a forces.csv (header {head[:2]})")
            rows = []
            for parts in reader:
                lineno = reader.line_num
                if len(parts) != len(head):
                    raise CSVError(f"{path}, line {lineno}: {len(parts)} values, expected {len(head)}")
                try:
                    rows.append([float(parts[0]), parts[1]] + [float(v) for v in parts[2:]])
                except ValueError:
                    raise CSVError(f"{path}, line {lineno}: not a number in {','.join(parts)[:80]!r}") from None
        except csv.Error as exc:
            raise CSVError(f"{path}, line {reader.line_num}: {exc}") from None
    return head, rows


def read(path):
    """forces.csv as {solid name: {column: list}} (for tests, plots and validation)."""
    head, rows = read_rows(path)
    out = {}
    for r in rows:
        cols = out.setdefault(r[1], {c: [] for c in head if c != "name"})
        for c, v in zip([h for h in head if h != "name"], [r[0]] + r[2:]):
            cols[c].append(v)
    return out
