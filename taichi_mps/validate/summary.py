"""The one table of validation results: a line per headline figure of each case's report.

Each harness's ``headline(results)`` gives rows ``(reference, metric, value, target, met)`` for
the default method (``met``: True, False, or None where the figure has no target);
:func:`write` puts them, case by case and linked to the case's ``report.md``, into
``<out>/README.md`` (rows of cases not run this time are kept from the file already there).
"""
import os
import re

from ..io.atomic import write_text

BEGIN = "<!-- BEGIN results: written by `python -m taichi_mps validate`; do not edit -->"
END = "<!-- END results -->"
HEAD = ["case", "reference", "metric", "default", "target", ""]


def verdict(met):
    return {True: "met", False: "missed", None: "—"}[met]


def rows(case, headline_rows, quick):
    """Markdown table rows of one case."""
    link = f"[`{case}`{' --quick' if quick else ''}]({case}/report.md)"
    return [f"| {link} | {ref} | {metric} | {value} | {target} | {verdict(met)} |"
            for ref, metric, value, target, met in headline_rows]


def _kept(text):
    """{case: [row, ...]} of an existing table."""
    out = {}
    if BEGIN in text and END in text:
        for line in text.split(BEGIN, 1)[1].split(END, 1)[0].splitlines():
            m = re.match(r"\| \[`(\w+)`", line)
            if m:
                out.setdefault(m.group(1), []).append(line)
    return out


def write(out_dir, new, order):
    """Write ``<out_dir>/README.md`` with ``new`` ({case: [markdown row, ...]}) and the rows of
    the other cases of ``order`` kept from the file already there; the text around the table
    is kept too."""
    path = os.path.join(out_dir, "README.md")
    old = open(path, encoding="utf-8").read() if os.path.isfile(path) else ""
    table = {**_kept(old), **new}
    body = ["| " + " | ".join(HEAD) + " |", "|" + "---|" * len(HEAD)]
    for case in order:
        body += table.get(case, [])
    block = BEGIN + "\n" + "\n".join(body) + "\n" + END
    if BEGIN in old and END in old:
        text = old.split(BEGIN, 1)[0] + block + old.split(END, 1)[1]
    else:
        text = ("# Validation results\n\nThe default method on every case of `python -m taichi_mps validate`; "
                "each case links to its report.\n\n" + block + "\n")
    write_text(path, text)
    return path
