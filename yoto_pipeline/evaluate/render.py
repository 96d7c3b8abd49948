"""The report as markdown (images and videos linked by file name) and as one self-contained HTML
page (PNG charts inline as base64 data URIs; videos inline too when small, else linked)."""
from __future__ import annotations

import base64
import html
from dataclasses import dataclass, field
from pathlib import Path

from .tables import Table

VIDEO_INLINE_MAX_BYTES = 2_000_000


@dataclass
class Document:
    """A report's content in order: headings, paragraphs, tables, images, videos."""
    title: str
    blocks: list[tuple[str, object]] = field(default_factory=list)

    def heading(self, text: str) -> None:
        self.blocks.append(("h2", text))

    def text(self, text: str) -> None:
        self.blocks.append(("p", text))

    def table(self, t: Table | None) -> None:
        if t is not None:
            self.blocks.append(("table", t))

    def image(self, name: str, caption: str) -> None:
        self.blocks.append(("img", (name, caption)))

    def video(self, name: str, caption: str) -> None:
        self.blocks.append(("video", (name, caption)))


def _md_cell(s: str) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def table_markdown(t: Table) -> str:
    lines = [f"**{t.title}**", "", "| " + " | ".join(_md_cell(h) for h in t.header) + " |",
             "|" + "|".join(["---"] + [":-:"] * (len(t.header) - 1)) + "|"]
    lines += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in t.rows]
    if t.caption:
        lines += ["", f"*{t.caption}*"]
    return "\n".join(lines)


def to_markdown(doc: Document) -> str:
    out = [f"# {doc.title}", ""]
    for kind, b in doc.blocks:
        if kind == "h2":
            out += [f"## {b}", ""]
        elif kind == "p":
            out += [str(b), ""]
        elif kind == "table":
            out += [table_markdown(b), ""]
        elif kind == "img":
            name, cap = b
            out += [f"![{cap}]({name})", ""]
        elif kind == "video":
            name, cap = b
            out += [f"- [{cap}]({name})"]
    return "\n".join(out).rstrip() + "\n"


def table_html(t: Table) -> str:
    e = html.escape
    head = "".join(f"<th>{e(h)}</th>" for h in t.header)
    rows = "".join("<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in r) + "</tr>" for r in t.rows)
    cap = f"<caption><b>{e(t.title)}</b><br><small>{e(t.caption)}</small></caption>"
    return f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>"


CSS = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}"
       "table{border-collapse:collapse;margin:1em 0}caption{text-align:left;padding:.3em 0}"
       "td,th{border:1px solid #bbb;padding:3px 8px;text-align:center;font-size:13px}"
       "th{background:#eee}td:first-child{text-align:left}img{max-width:100%}"
       "figure{display:inline-block;margin:.5em}figcaption{font-size:12px}")


def to_html(doc: Document, folder: Path) -> str:
    """The page; images (and small videos) are read from folder and inlined."""
    e = html.escape
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{e(doc.title)}</title>"
             f"<style>{CSS}</style></head><body><h1>{e(doc.title)}</h1>"]
    for kind, b in doc.blocks:
        if kind == "h2":
            parts.append(f"<h2>{e(str(b))}</h2>")
        elif kind == "p":
            parts.append(f"<p>{e(str(b))}</p>")
        elif kind == "table":
            parts.append(table_html(b))
        elif kind == "img":
            name, cap = b
            data = base64.b64encode((folder / name).read_bytes()).decode()
            parts.append(f"<figure><img alt='{e(cap)}' src='data:image/png;base64,{data}'>"
                         f"<figcaption>{e(cap)}</figcaption></figure>")
        elif kind == "video":
            name, cap = b
            p = folder / name
            src = (f"data:video/mp4;base64,{base64.b64encode(p.read_bytes()).decode()}"
                   if p.stat().st_size <= VIDEO_INLINE_MAX_BYTES else e(name))
            parts.append(f"<figure><video controls width='320' src='{src}'></video>"
                         f"<figcaption>{e(cap)}</figcaption></figure>")
    parts.append("</body></html>\n")
    return "".join(parts)


__all__ = ["Document", "table_html", "table_markdown", "to_html", "to_markdown"]
