"""report.html from report.md: a converter for the small Markdown subset the report writes.

No Markdown package is a dependency of suspsim (python-markdown is not installed with it),
and report.md uses only: ATX headings (#, ##, ###), paragraphs, "- " bullet lists, pipe
tables (a header row, a |---| row, body rows; no pipe inside a cell), and inline images
![alt](src), links [text](href) and `code`. Everything else is text, escaped. Images are
inline <img> elements, so the page shows the figures from the same folder.
"""

from __future__ import annotations

import html
import re

_CSS = """body { font-family: sans-serif; max-width: 70em; margin: 1em auto; padding: 0 1em;
  line-height: 1.4; }
img { max-width: 100%; height: auto; }
table { border-collapse: collapse; font-size: 0.85em; }
th, td { border: 1px solid #bbb; padding: 0.2em 0.4em; text-align: left; }
th { background: #eee; }
code { background: #f4f4f4; padding: 0 0.2em; }"""

# one inline element: image, link or code span (an image before a link: it starts with !)
_INLINE = re.compile(r"!\[([^\]]*)\]\(([^)\s]+)\)|\[([^\]]+)\]\(([^)\s]+)\)|`([^`]+)`")


def inline(text: str) -> str:
    """HTML of one line of Markdown text: images, links and code spans; the rest escaped."""
    out, pos = [], 0
    for m in _INLINE.finditer(text):
        out.append(html.escape(text[pos:m.start()]))
        alt, src, label, href, code = m.groups()
        if src is not None:
            out.append(f'<img src="{html.escape(src)}" alt="{html.escape(alt)}">')
        elif href is not None:
            out.append(f'<a href="{html.escape(href)}">{inline(label)}</a>')
        else:
            out.append(f"<code>{html.escape(code)}</code>")
        pos = m.end()
    out.append(html.escape(text[pos:]))
    return "".join(out)


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _is_rule(line: str) -> bool:
    """The |---|---| line below a table's header."""
    return bool(re.fullmatch(r"\|?(\s*:?-+:?\s*\|)+\s*:?-*:?\s*", line.strip()))


def markdown_to_html(text: str, title: str = "report") -> str:
    """A complete HTML page of the Markdown `text` (the subset of the module docstring)."""
    body: list[str] = []
    lines = text.splitlines()
    k = 0
    while k < len(lines):
        line = lines[k]
        if not line.strip():
            k += 1
        elif m := re.match(r"(#{1,6})\s+(.*)", line):
            level = len(m.group(1))
            body.append(f"<h{level}>{inline(m.group(2).strip())}</h{level}>")
            k += 1
        elif line.startswith("- "):
            items = []
            while k < len(lines) and lines[k].startswith("- "):
                items.append(f"<li>{inline(lines[k][2:].strip())}</li>")
                k += 1
            body.append("<ul>\n" + "\n".join(items) + "\n</ul>")
        elif line.lstrip().startswith("|") and k + 1 < len(lines) and _is_rule(lines[k + 1]):
            head = "".join(f"<th>{inline(c)}</th>" for c in _cells(line))
            rows = []
            k += 2
            while k < len(lines) and lines[k].lstrip().startswith("|"):
                rows.append("<tr>" + "".join(f"<td>{inline(c)}</td>" for c in _cells(lines[k]))
                            + "</tr>")
                k += 1
            body.append(f"<table>\n<thead><tr>{head}</tr></thead>\n<tbody>\n"
                        + "\n".join(rows) + "\n</tbody>\n</table>")
        else:  # a paragraph: the following lines up to a blank line or another block
            para = [inline(line.strip())]
            k += 1
            while (k < len(lines) and lines[k].strip()
                   and not re.match(r"#{1,6}\s|- |\s*\|", lines[k])):
                para.append(inline(lines[k].strip()))
                k += 1
            body.append("<p>" + "\n".join(para) + "</p>")
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{html.escape(title)}</title>\n<style>\n{_CSS}\n</style>\n</head>\n<body>\n"
            + "\n".join(body) + "\n</body>\n</html>\n")
