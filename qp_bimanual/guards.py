"""Guards on everything that comes from outside: numbers written as text, input and
output paths, NPZ archives, JSON output, and the length of a run.

Each guard raises an error of :mod:`qp_bimanual.errors` that names the file (or option)
and the problem, so the command line turns it into ``qp-bimanual: error: ...`` and exit
status 2 instead of a traceback, a hang or an allocation of petabytes.

Documented bounds (module constants):

* :data:`MAX_TICKS`: control ticks of one run (and model-clock steps of one recording).
* :data:`MAX_SAMPLE_GAP_S`: the longest gap between consecutive samples of a file.
* :data:`MAX_ABS_TIME_S`: the largest |t| of a sample.
* :data:`MAX_NPZ_MEMBERS`, :data:`MAX_NPZ_MEMBER_BYTES`: arrays in an ``.npz`` and the
  uncompressed size of each.
"""

from __future__ import annotations

import json
import math
import os
import re
import stat
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.lib import format as npy_format

from qp_bimanual.errors import ConfigError, QPBimanualError

MAX_TICKS = 10_000_000
"""[ticks] The most control ticks of one run: 27.8 h at the default 10 ms tick (a file or
duration implying more is refused before the run starts: split it, or raise ``--dt``).
Also the most model-clock steps the classifier computes for one recording."""
MAX_SAMPLE_GAP_S = 60.0
"""[s] The longest gap allowed between consecutive samples of a trajectory file: a
tracker outage that long is a new session (split the file there), and replaying it would
be that many seconds of stale ticks."""
MAX_GOAL_NOISE = 1.0
"""[m] The largest goal noise of the negative control (``ControllerConfig.goal_noise``,
``--perturb-goals`` in mm)."""
MAX_ABS_TIME_S = 1e10
"""[s] The largest |t| of a sample (Unix time is ~1.7e9 s): beyond it float64 tick times
lose microsecond resolution."""
MAX_NPZ_MEMBERS = 64
"""Arrays in one ``.npz`` (trajectory or model file)."""
MAX_NPZ_MEMBER_BYTES = 1 << 30
"""[bytes] Uncompressed size of one array of an ``.npz`` (1 GiB: 10^7 samples of
positions are 240 MB)."""

# ------------------------------------------------------------------------------------
# Strict numbers

# ASCII decimal or scientific notation only: float() also takes "0.3_2_7" (underscores)
# and "０.３３" (any Unicode digits), which no tracker writes and which hide typos.
_DECIMAL = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_INTEGER = re.compile(r"[+-]?[0-9]+")
_NON_FINITE = frozenset(
    sign + word for sign in ("", "+", "-") for word in ("nan", "inf", "infinity")
)
_BLANKS = " \t"


def parse_float(text: str, *, allow_non_finite: bool = False) -> float:
    """``text`` (surrounding spaces or tabs allowed) as a float: ASCII decimal or
    scientific notation; ``nan``/``inf``/``infinity`` (any case, signed) only with
    ``allow_non_finite``. Raises ``ValueError`` otherwise."""
    s = text.strip(_BLANKS)
    if _DECIMAL.fullmatch(s) or (allow_non_finite and s.lower() in _NON_FINITE):
        return float(s)
    raise ValueError(f"not a number in decimal notation: {text!r}")


def parse_int(text: str) -> int:
    """``text`` as an integer of ASCII digits (optional sign). Raises ``ValueError``."""
    s = text.strip(_BLANKS)
    if not _INTEGER.fullmatch(s) or len(s) > 40:
        raise ValueError(f"not an integer: {text!r}")
    return int(s)


def float_lenient_text(text: str) -> bool:
    """True if ``float()`` could accept ``text`` where :func:`parse_float` (with
    non-finite values allowed) would not: non-ASCII characters or underscores. For ASCII
    text without ``_``, ``float()`` and ``parse_float`` agree up to exotic whitespace,
    so a reader can use the fast ``float()`` after this one check per row."""
    return not text.isascii() or "_" in text


# ------------------------------------------------------------------------------------
# Paths


def _kind(mode: int) -> str:
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def check_input_file(
    path: str | os.PathLike[str], fail: Callable[[str], Exception], what: str = "file"
) -> Path:
    """``path`` if it is an existing regular file; else raise ``fail(problem)``.

    FIFOs, devices and sockets are refused before they are opened (reading one blocks
    forever or never ends), and so are folders.
    """
    p = Path(path)
    try:
        mode = os.stat(p).st_mode
    except FileNotFoundError:
        raise fail(f"{what} not found") from None
    except NotADirectoryError:
        raise fail(f"{what} not found (a folder of its path is a file)") from None
    except OSError as exc:
        raise fail(f"cannot be read ({exc.strerror or exc})") from None
    except ValueError:  # a NUL character in the path
        raise fail("is not a valid path (it holds a NUL character)") from None
    if stat.S_ISDIR(mode):
        raise fail(f"is a folder, not a {what}")
    if not stat.S_ISREG(mode):
        raise fail(f"is {_kind(mode)}, not a regular {what}; copy the data to a file first")
    return p


def _existing_ancestor(p: Path) -> Path:
    parent = p.parent
    while not os.path.lexists(parent) and parent != parent.parent:
        parent = parent.parent
    return parent


def _output_path(path: str | os.PathLike[str], option: str) -> Path:
    if "\x00" in os.fspath(path):
        raise ConfigError(f"{option} {path!r}: not a valid path (it holds a NUL character)")
    return Path(path)


def check_output_file(path: str | os.PathLike[str], option: str) -> Path:
    """``path`` if a file can be written there (missing folders are created when it is
    written); else :class:`ConfigError` naming ``option``. Checked before a run, so a bad
    output path fails at once and not after the whole run."""
    p = _output_path(path, option)
    if p.is_dir():
        raise ConfigError(f"{option} {p}: is a folder; give a file name inside it")
    ancestor = _existing_ancestor(p)
    if not ancestor.is_dir():
        raise ConfigError(
            f"{option} {p}: {ancestor} is not a folder (it is a file or a broken link); "
            "choose another path"
        )
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise ConfigError(f"{option} {p}: folder {ancestor} is not writable")
    return p


def check_output_dir(path: str | os.PathLike[str], option: str) -> Path:
    """``path`` if it is a folder or can be created as one; else :class:`ConfigError`."""
    p = _output_path(path, option)
    if os.path.lexists(p) and not p.is_dir():
        raise ConfigError(f"{option} {p}: exists and is not a folder; choose another path")
    if not p.exists():
        ancestor = _existing_ancestor(p)
        if not ancestor.is_dir():
            raise ConfigError(f"{option} {p}: {ancestor} is not a folder; choose another path")
        if not os.access(ancestor, os.W_OK | os.X_OK):
            raise ConfigError(f"{option} {p}: folder {ancestor} is not writable")
    elif not os.access(p, os.W_OK | os.X_OK):
        raise ConfigError(f"{option} {p}: folder is not writable")
    return p


# ------------------------------------------------------------------------------------
# NPZ archives

_NPZ_ERRORS = (
    zipfile.BadZipFile,
    zlib.error,
    EOFError,
    OSError,
    ValueError,
    KeyError,
    NotImplementedError,  # unsupported compression method
    RuntimeError,  # encrypted member
    UnicodeDecodeError,
    SyntaxError,  # numpy's header parser
    TypeError,
    MemoryError,
)


def load_npz(path: str | os.PathLike[str], fail: Callable[[str], Exception]) -> dict[str, Any]:
    """The arrays of the ``.npz`` ``path`` (name -> array), never unpickling anything.

    Every ``.npy`` member's header is read first and checked: no object dtype (that
    would need pickle), and shape × itemsize no larger than the member's uncompressed
    size from the zip directory (a header claiming shape (10^15,) is refused instead of
    allocated), itself at most :data:`MAX_NPZ_MEMBER_BYTES`. Members not named ``*.npy``
    are ignored. Any corruption (flipped bytes, truncation, bad CRC) raises
    ``fail(problem)``.
    """
    p = check_input_file(path, fail)
    try:
        with zipfile.ZipFile(p) as archive:
            infos = [i for i in archive.infolist() if i.filename.endswith(".npy")]
            if len(infos) > MAX_NPZ_MEMBERS:
                raise fail(f"holds {len(infos)} arrays, more than the maximum {MAX_NPZ_MEMBERS}")
            arrays: dict[str, Any] = {}
            for info in infos:
                name = info.filename[: -len(".npy")]
                if info.file_size > MAX_NPZ_MEMBER_BYTES:
                    raise fail(
                        f"array {name!r} is {info.file_size} bytes uncompressed, more than "
                        f"the maximum {MAX_NPZ_MEMBER_BYTES}"
                    )
                with archive.open(info) as member:
                    _check_npy_header(member, name, info.file_size, fail)
                with archive.open(info) as member:
                    arrays[name] = npy_format.read_array(member, allow_pickle=False)
            return arrays
    except QPBimanualError:
        raise
    except _NPZ_ERRORS as exc:
        if isinstance(exc, MemoryError):
            raise fail("not a readable .npz archive (an array does not fit in memory)") from None
        raise fail(f"not a readable .npz archive ({type(exc).__name__}: {exc})") from None


def _check_npy_header(member: Any, name: str, size: int, fail: Callable[[str], Exception]) -> None:
    """Refuse an object dtype or a shape larger than the ``size`` bytes the member holds."""
    version = npy_format.read_magic(member)
    if version == (1, 0):
        shape, _, dtype = npy_format.read_array_header_1_0(member)
    elif version == (2, 0):
        shape, _, dtype = npy_format.read_array_header_2_0(member)
    else:
        raise fail(f"array {name!r} uses .npy format version {version}; expected 1.0 or 2.0")
    if dtype.hasobject:
        raise fail(
            f"holds an object (pickled) array {name!r}, which is never loaded; arrays must "
            "be numeric or strings"
        )
    if any(not isinstance(n, int) or n < 0 for n in shape):
        raise fail(f"array {name!r} has an invalid shape {shape!r}")
    nbytes = math.prod(shape) * dtype.itemsize  # Python ints: cannot overflow
    if nbytes > size:
        raise fail(
            f"array {name!r}: its header claims shape {shape} ({nbytes} bytes) but the "
            f"archive holds only {size} bytes for it (corrupt or hostile file)"
        )


# ------------------------------------------------------------------------------------
# JSON


def json_safe(obj: Any, default: Callable[[Any], Any] | None = None) -> Any:
    """``obj`` with every non-finite float replaced by ``None`` (JSON ``null``), tuples
    as lists; other types go through ``default`` (if given) first."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if obj is None or isinstance(obj, (str, int)):
        return obj
    if isinstance(obj, dict):
        return {k: json_safe(v, default) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v, default) for v in obj]
    if isinstance(obj, np.generic):
        return json_safe(obj.item(), default)
    if default is not None:
        return json_safe(default(obj), default)
    return obj


def json_text(
    obj: Any, *, indent: int | None = 2, default: Callable[[Any], Any] | None = None
) -> str:
    """Strictly valid JSON for ``obj`` (``null`` for NaN and ±inf, never bare ``NaN``)."""
    return json.dumps(json_safe(obj, default), indent=indent, allow_nan=False)


# ------------------------------------------------------------------------------------
# Run length


def tick_count(
    span_s: float,
    dt: float,
    fail: Callable[[str], Exception],
    advice: str = "shorten or split the input, or use a longer --dt",
) -> int:
    """Ticks of a run over ``span_s`` seconds at ``dt``: floor(span / dt) + 1; raises
    ``fail(problem)`` if that is not finite or exceeds :data:`MAX_TICKS` (computed in
    float first, so 1e308 s is refused instead of overflowing)."""
    ratio = span_s / dt
    if not (math.isfinite(ratio) and ratio >= 0.0):
        raise fail(f"{span_s!r} s at {dt!r} s per tick is not a finite number of ticks")
    if ratio + 1.0 > MAX_TICKS:
        raise fail(
            f"{span_s:g} s at a {dt:g} s tick is {math.floor(ratio) + 1:.0f} ticks, more than "
            f"the maximum {MAX_TICKS} of one run; {advice}"
        )
    return int(math.floor(ratio + 1e-9)) + 1
