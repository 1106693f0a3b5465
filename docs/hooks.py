"""MkDocs hooks of the probrl book.

The Python package's docstrings cross-reference in Sphinx's roles (``:func:`load```),
which read well in ``help()``; mkdocstrings renders them as text, so the role prefix is
dropped here and the name stays a code span.
"""

import re

_ROLE = re.compile(r":(?:func|mod|class|meth|attr|data|obj):(<code>)")


def on_page_content(html, **kwargs):
    """Drops Sphinx role prefixes before code spans in a rendered page."""
    return _ROLE.sub(r"\1", html)
