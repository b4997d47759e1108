"""One self-contained HTML page summarising a run: headings, summary lines, pictures.

Images are referenced by relative path, so the folder can be zipped and opened anywhere.
"""
from __future__ import annotations

import html
from dataclasses import dataclass, field
from pathlib import Path

from ..io.registry import atomic_output


@dataclass
class Section:
    title: str
    lines: list[str] = field(default_factory=list)
    images: list[Path] = field(default_factory=list)


_STYLE = """
body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;color:#222}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
pre{background:#f6f6f6;padding:.8em;overflow-x:auto}img{max-width:100%;border:1px solid #ddd;margin:.4em 0}
.grid{display:grid;grid-template-columns:repeat(auto-fit,minmax(420px,1fr));gap:.8em}
"""


def _linked(line: str, folder: Path) -> str:
    """A summary line, escaped, with each word that names a file inside ``folder`` (as printed: relative
    to the working folder, or to the page) made a link relative to the page."""
    out = []
    for word in line.split(" "):
        core = word.rstrip(",;:)")
        target = None
        for candidate in (Path(core), folder / core):
            try:
                if core and candidate.is_file():
                    target = candidate.resolve().relative_to(folder.resolve())
                    break
            except (OSError, ValueError):
                continue
        if target is None:
            out.append(html.escape(word))
        else:
            tail = word[len(core):]
            out.append(f"<a href='{html.escape(str(target))}'>{html.escape(core)}</a>{html.escape(tail)}")
    return " ".join(out)


def write_report(path, title: str, sections: list[Section]) -> Path:
    """Write a self-contained HTML page of ``sections`` under ``title`` to ``path`` (atomically); returns the path."""
    path = Path(path)
    parts = [f"<!doctype html><meta charset='utf-8'><title>{html.escape(title)}</title><style>{_STYLE}</style>",
             f"<h1>{html.escape(title)}</h1>"]
    for s in sections:
        parts.append(f"<h2>{html.escape(s.title)}</h2>")
        if s.lines:
            parts.append("<pre>" + "\n".join(_linked(line, path.parent) for line in s.lines) + "</pre>")
        if s.images:
            parts.append("<div class='grid'>")
            for img in s.images:
                rel = Path(img).resolve().relative_to(path.parent.resolve()) if Path(img).is_absolute() else Path(img)
                parts.append(f"<figure><img src='{html.escape(str(rel))}' alt='{html.escape(rel.name)}'>"
                             f"<figcaption>{html.escape(rel.name)}</figcaption></figure>")
            parts.append("</div>")
    with atomic_output(path) as tmp:
        tmp.write_text("\n".join(parts), encoding="utf-8")
    return path
