"""A validation report: markdown with tables and figures, plus CSVs of every table."""
import csv
import os

from ..io.atomic import write_text


def table(headers, rows):
    out = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def pyplot():
    """matplotlib.pyplot on the Agg backend, or None when matplotlib is not installed."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    return plt


class Report:
    def __init__(self, out_dir, title):
        self.dir = out_dir
        os.makedirs(out_dir, exist_ok=True)
        self.parts = [f"# {title}\n"]
        self.tables = []

    def text(self, s):
        self.parts.append(s + "\n")

    def table(self, caption, headers, rows):
        self.parts.append(f"**{caption}**\n\n" + table(headers, rows) + "\n")
        name = f"table_{len(self.tables) + 1}.csv"
        with open(os.path.join(self.dir, name), "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(headers)
            w.writerows(rows)
        self.tables.append((caption, headers, rows))

    def pyplot(self):
        """matplotlib.pyplot, or None after noting in the report that plots were skipped."""
        plt = pyplot()
        if plt is None:
            self.text("(plots skipped: matplotlib is not installed)")
        return plt

    def figure(self, fig, name, caption):
        fig.savefig(os.path.join(self.dir, name))
        self.parts.append(f"![{caption}]({name})\n")

    def markdown(self):
        return "\n".join(self.parts)

    def write(self):
        write_text(os.path.join(self.dir, "report.md"), self.markdown())
