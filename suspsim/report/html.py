"""report.html from report.md, and the escaping of the text that goes into report.md.

The page is rendered by markdown-it-py (CommonMark with pipe tables: its "js-default"
preset) with raw HTML off, so nothing in report.md can become an element the report did
not write; links are checked by markdown-it's own validator (no javascript:, vbscript:,
file: or data: URLs other than images). Images are inline <img> elements, so the page shows
the figures from the same folder.

Every string that comes from the data (variant, series and campaign names, labels, run
ids, paths, messages) goes through `escape` before it enters the Markdown: a label like
"![x](http://…)" or "<script>" then shows as those characters, in report.md as in
report.html, and a "|" or a newline cannot break a table.
"""

from __future__ import annotations

import html
import re

from markdown_it import MarkdownIt

_CSS = """body { font-family: sans-serif; max-width: 70em; margin: 1em auto; padding: 0 1em;
  line-height: 1.4; }
img { max-width: 100%; height: auto; }
table { border-collapse: collapse; font-size: 0.85em; }
th, td { border: 1px solid #bbb; padding: 0.2em 0.4em; text-align: left; }
th { background: #eee; }
code { background: #f4f4f4; padding: 0 0.2em; }"""

# the characters that can open an inline construct (link, image, emphasis, code span,
# strikethrough, raw HTML, entity) or end a table cell; a backslash makes each a literal
# (CommonMark escapes any ASCII punctuation). A user string never starts a line of
# report.md, so the block markers (#, -, >, 1.) need none.
# "_" only where it can open or close emphasis: not between two letters or digits (as in
# pore_pressure, which then reads as typed in report.md)
_SPECIAL = re.compile(r"([\\`*\[\]<>!|&~]|(?<![^\W_])_|_(?![^\W_]))")


def escape(value: object) -> str:
    """`value` as Markdown text that renders as exactly its characters: the characters of
    _SPECIAL backslash-escaped (an underscore inside a word needs none) (no link, image, emphasis, code span, raw HTML or table
    cell boundary can start from them), line breaks and other control characters as
    spaces (a newline would end a table row or a paragraph)."""
    text = "".join(" " if (ord(c) < 32 or ord(c) == 127) else c for c in str(value))
    return _SPECIAL.sub(r"\\\1", text)


def _parser() -> MarkdownIt:
    # js-default: CommonMark plus tables and strikethrough, html=False (raw HTML is text),
    # no linkify; typographer off (the report's "--fit-unsteady" must stay as typed)
    return MarkdownIt("js-default", {"html": False, "typographer": False})


def markdown_to_html(text: str, title: str = "report") -> str:
    """A complete HTML page of the Markdown `text`."""
    body = _parser().render(text)
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{html.escape(title)}</title>\n<style>\n{_CSS}\n</style>\n</head>\n<body>\n"
            + body + "</body>\n</html>\n")
