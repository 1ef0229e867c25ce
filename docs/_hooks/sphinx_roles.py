"""mkdocs hook: render the Sphinx roles of jaxdem's docstrings (``:class:`~a.b.C```,
``:func:`f```, ...) as plain code, as Sphinx would show them: the role dropped, and a
leading ``~`` shortening the name to its last part."""

from __future__ import annotations

import re

ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|data|attr|obj|exc|const):<code>(~?)([^<]*)</code>")


def _plain(m):
    short, name = m.group(1), m.group(2)
    return f"<code>{name.rsplit('.', 1)[-1] if short else name}</code>"


def on_page_content(html, page, config, files):
    return ROLE.sub(_plain, html)
