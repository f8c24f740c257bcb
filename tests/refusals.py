"""The contract for bad input: one clear line, raised as `app.errors.UserError`."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from app.errors import UserError


def one_line_refusal(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> str:
    """Call fn(*args, **kwargs), which must raise UserError with one non-empty line (no
    newline, no surrounding blanks); returns that line for the caller's own asserts."""
    with pytest.raises(UserError) as info:
        fn(*args, **kwargs)
    text = str(info.value)
    assert text and "\n" not in text and text.strip() == text, repr(text)
    return text
