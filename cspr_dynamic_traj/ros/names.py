"""Namespaces given on a command line (``--ns``, ``--remap-prefix``), checked before use."""

import re

# ROS 2 namespace tokens: letters, digits and underscores, none starting with a digit.
_NAMESPACE = re.compile(r'^(/[A-Za-z_][A-Za-z0-9_]*)+$')


def normalize_namespace(text: str, option: str) -> str:
    """Return ``text`` as an absolute namespace (``cspr`` -> ``/cspr``); ValueError if bad."""
    name = '/' + text.strip('/') if text else ''
    if not _NAMESPACE.match(name) or '//' in text:
        raise ValueError(f'{option}: got {text!r}; accepted: a namespace such as /cspr '
                         '(tokens of letters, digits and _, none starting with a digit)')
    return name
