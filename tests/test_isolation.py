"""The test session's guards of the user's folders (``tests/conftest.py``) hold."""

from __future__ import annotations

import tempfile
from pathlib import Path


def test_libraries_default_folders_are_pytests_for_the_session(tmp_path_factory):
    import matplotlib

    base = tmp_path_factory.getbasetemp()
    # matplotlib's config and font cache default to $HOME/.config and $HOME/.cache
    assert Path(matplotlib.get_configdir()).is_relative_to(base)
    assert Path(matplotlib.get_cachedir()).is_relative_to(base)
    assert Path(tempfile.gettempdir()).is_relative_to(base)  # SB3's log folders, and others'
