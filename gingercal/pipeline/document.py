"""A small document model written both as Markdown and as one self-contained HTML page.

The report is built once as a list of blocks (headings, paragraphs, tables,
figures, lists) and rendered twice: ``report.md`` links its figures by relative
path, ``report.html`` embeds them as base64 data URIs, so the page can be mailed
or archived alone.  The HTML carries a few lines of script that count the
figures that loaded and write the count into ``body[data-figures]`` (``"7/7"``),
which the headless-browser test reads.
"""

from __future__ import annotations

import base64
import html
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence


@dataclass(frozen=True)
class Heading:
    text: str
    level: int = 2


@dataclass(frozen=True)
class Para:
    text: str


@dataclass(frozen=True)
class Bullets:
    items: tuple[str, ...]


@dataclass(frozen=True)
class Table:
    header: tuple[str, ...]
    rows: tuple[tuple[Any, ...], ...]
    caption: str = ""


@dataclass(frozen=True)
class Figure:
    path: Path
    caption: str
    width: int = 0  # display width in px in the HTML page (0: the page's width)


@dataclass
class Document:
    title: str
    blocks: list = field(default_factory=list)

    def add(self, *blocks) -> None:
        self.blocks.extend(blocks)

    @property
    def figures(self) -> list[Figure]:
        return [b for b in self.blocks if isinstance(b, Figure)]


def cell(v: Any, digits: int = 4) -> str:
    """A table cell: numbers to ``digits`` significant figures, None as an en dash."""
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def _md_escape(text: str) -> str:
    return text.replace("|", "\\|")


def to_markdown(doc: Document, base: Path) -> str:
    """Markdown; figure paths relative to ``base`` (the folder the .md is written to)."""
    out = [f"# {doc.title}", ""]
    for b in doc.blocks:
        if isinstance(b, Heading):
            out += ["#" * b.level + " " + b.text, ""]
        elif isinstance(b, Para):
            out += [b.text, ""]
        elif isinstance(b, Bullets):
            out += [f"- {t}" for t in b.items] + [""]
        elif isinstance(b, Table):
            out.append("| " + " | ".join(_md_escape(h) for h in b.header) + " |")
            out.append("|" + "|".join("---" for _ in b.header) + "|")
            out += ["| " + " | ".join(_md_escape(cell(c)) for c in r) + " |" for r in b.rows]
            out += ([f"*{b.caption}*"] if b.caption else []) + [""]
        elif isinstance(b, Figure):
            rel = Path(os.path.relpath(b.path, base)).as_posix()
            out += [f"![{b.caption}]({rel})", "", f"*{b.caption}*", ""]
    return "\n".join(out).rstrip() + "\n"


_CSS = """
body{font-family:Georgia,'DejaVu Serif',serif;max-width:60em;margin:2em auto;padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.7em;border-bottom:2px solid #555}h2{font-size:1.3em;margin-top:1.8em;border-bottom:1px solid #bbb}
h3{font-size:1.1em}table{border-collapse:collapse;margin:.6em 0;font-size:.9em}
th,td{border:1px solid #bbb;padding:.2em .5em;text-align:left;vertical-align:top}th{background:#eee}
td.n{text-align:right;white-space:nowrap}caption{caption-side:bottom;font-style:italic;font-size:.9em;
text-align:left;padding-top:.3em}figure{margin:1em 0}img{max-width:100%;border:1px solid #ddd}
figcaption{font-style:italic;font-size:.9em}
"""

_SCRIPT = """
<script>
(function(){
  function count(){var im=document.images,ok=0;for(var i=0;i<im.length;i++){if(im[i].complete&&im[i].naturalWidth>0)ok++;}
    document.body.setAttribute('data-figures',ok+'/'+im.length);}
  window.addEventListener('load',count);
})();
</script>
"""


def _num_class(v: Any) -> str:
    return ' class="n"' if isinstance(v, (int, float)) and not isinstance(v, bool) else ""


#: Figures larger than this are embedded as a JPEG at most EMBED_WIDTH px wide (photo overlays, renders), so
#: that the page stays a few MB; plots below it are embedded as they are.
EMBED_MAX_BYTES = 400_000
EMBED_WIDTH = 1400


def _img_src(path: Path) -> str:
    data = path.read_bytes()
    mime = "image/png" if path.suffix.lower() == ".png" else "image/jpeg"
    if len(data) > EMBED_MAX_BYTES:
        import cv2
        import numpy as np

        im = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        if im is not None:
            if im.shape[1] > EMBED_WIDTH:
                im = cv2.resize(im, (EMBED_WIDTH, round(im.shape[0] * EMBED_WIDTH / im.shape[1])),
                                interpolation=cv2.INTER_AREA)
            ok, buf = cv2.imencode(".jpg", im, [cv2.IMWRITE_JPEG_QUALITY, 88])
            if ok:
                data, mime = buf.tobytes(), "image/jpeg"
    return f"data:{mime};base64," + base64.b64encode(data).decode("ascii")


def to_html(doc: Document) -> str:
    """One self-contained HTML page (figures embedded)."""
    e = html.escape
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">', f"<title>{e(doc.title)}</title>",
             f"<style>{_CSS}</style></head>", '<body data-figures="pending">', f"<h1>{e(doc.title)}</h1>"]
    for b in doc.blocks:
        if isinstance(b, Heading):
            parts.append(f"<h{b.level}>{e(b.text)}</h{b.level}>")
        elif isinstance(b, Para):
            parts.append(f"<p>{e(b.text)}</p>")
        elif isinstance(b, Bullets):
            parts.append("<ul>" + "".join(f"<li>{e(t)}</li>" for t in b.items) + "</ul>")
        elif isinstance(b, Table):
            head = "".join(f"<th>{e(h)}</th>" for h in b.header)
            body = "".join("<tr>" + "".join(f"<td{_num_class(c)}>{e(cell(c))}</td>" for c in r) + "</tr>"
                           for r in b.rows)
            cap = f"<caption>{e(b.caption)}</caption>" if b.caption else ""
            parts.append(f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
        elif isinstance(b, Figure):
            style = f' style="width:{b.width}px"' if b.width else ""
            parts.append(f'<figure><img src="{_img_src(b.path)}" alt="{e(b.caption)}"{style}>'
                         f"<figcaption>{e(b.caption)}</figcaption></figure>")
    parts += [_SCRIPT, "</body></html>"]
    return "\n".join(parts) + "\n"


def rows(items: Sequence[Sequence[Any]]) -> tuple[tuple[Any, ...], ...]:
    return tuple(tuple(r) for r in items)
