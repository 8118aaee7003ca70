"""Process-level helpers of the command line: compile cache, Ctrl-C, memory.

Host code; nothing here is traced.  The library itself never calls these
(importing gqjax changes no JAX setting); the CLI does, and an API user may:

* :func:`enable_compilation_cache` turns on JAX's persistent compilation
  cache in the user's cache directory, so a second process reuses the XLA
  programs of the first instead of compiling them again.
* :func:`install_interrupt_handler` makes Ctrl-C exit at once with code 130
  (even while XLA compiles or runs, when Python's own KeyboardInterrupt
  would wait), deleting the output files still being written.
* :func:`atomic_output` writes a file under a temporary name and renames it
  when complete, so an interrupted or failed command leaves no partial file.
* :func:`available_memory` / :func:`check_memory` refuse oversized requests
  before the work starts.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import sys
import threading
from pathlib import Path
from typing import Callable, Optional

from gqjax import defaults

# Environment variables of the cache (README, "Compilation cache").
CACHE_ENV = "GQJAX_CACHE_DIR"        # a directory, or "0"/"off" to disable
EXIT_INTERRUPTED = 130               # 128 + SIGINT, the shell's convention


# --- compilation cache ------------------------------------------------------------

def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/gqjax/jax`` (default ``~/.cache/gqjax/jax``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "gqjax" / "jax"


def cache_disabled_by_env() -> bool:
    return os.environ.get(CACHE_ENV, "").strip().lower() in ("0", "off", "false", "no", "none")


def enable_compilation_cache(path=None) -> Optional[Path]:
    """Turn on JAX's persistent compilation cache.

    Every compiled program is stored (no minimum compile time or size: the
    engine's programs are many, and even the small ones take seconds to
    compile on a CPU), keyed by JAX on the program, the JAX/XLA version and
    the device, so a stale entry is never used.

    Args:
      path: cache directory; default ``$GQJAX_CACHE_DIR`` if set, else
        :func:`default_cache_dir`.
    Returns:
      the directory in use, or None when it cannot be created (the cache
      then stays off; nothing else changes).
    """
    import jax

    env = os.environ.get(CACHE_ENV, "").strip()
    d = Path(path) if path is not None else (Path(env) if env and not cache_disabled_by_env()
                                              else default_cache_dir())
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(d))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return d


# --- Ctrl-C and partial outputs ------------------------------------------------------

_pending: set = set()        # temporary files/folders an interrupt must delete
_pending_lock = threading.Lock()
_installed = False


def _cleanup_pending():
    with _pending_lock:
        paths = list(_pending)
        _pending.clear()
    for p in paths:
        try:
            if os.path.isdir(p):
                shutil.rmtree(p, ignore_errors=True)
            else:
                os.unlink(p)
        except OSError:
            pass


def install_interrupt_handler(message: Callable[[], str]) -> bool:
    """Exit with 130 within milliseconds of Ctrl-C (SIGINT) or SIGTERM.

    Python runs its signal handlers only between bytecodes of the main
    thread, so a KeyboardInterrupt waits for a running XLA compile or
    computation (tens of seconds).  The C-level handler still writes the
    signal number to the wakeup fd at once; a watcher thread reads it,
    deletes the pending temporary outputs, prints ``message()`` and ends the
    process with ``os._exit``.

    Args:
      message: returns the line printed to stderr on interrupt.
    Returns:
      True if installed (main thread only), else False.
    """
    global _installed
    if _installed:
        return True
    if threading.current_thread() is not threading.main_thread():
        return False
    r, w = os.pipe()
    os.set_blocking(w, False)

    def watch():
        while True:
            try:
                data = os.read(r, 1)
            except OSError:
                return
            if not data:
                return
            if data[0] in (signal.SIGINT, signal.SIGTERM):
                _cleanup_pending()
                try:
                    sys.stderr.write("\n" + message() + "\n")
                    sys.stderr.flush()
                except Exception:
                    pass
                os._exit(EXIT_INTERRUPTED)

    # A Python-level handler must be set for the wakeup fd to be written;
    # this one does nothing, so only the watcher acts.
    signal.signal(signal.SIGINT, lambda *_: None)
    signal.signal(signal.SIGTERM, lambda *_: None)
    signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    threading.Thread(target=watch, name="gqjax-interrupt", daemon=True).start()
    _installed = True
    return True


@contextlib.contextmanager
def atomic_output(path, *, directory: bool = False):
    """Write ``path`` under a temporary name; rename it into place on success.

    Args:
      path: the final file (or folder, with ``directory=True``).
      directory: the temporary is a folder whose files are moved into
        ``path`` (created if needed) on success; files already in ``path``
        and not rewritten are kept.
    Yields:
      the temporary path to write.  On an exception or an interrupt it is
      deleted and ``path`` is untouched.
    """
    path = Path(path)
    parent = path.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = parent / f".{path.name}.partial-{os.getpid()}"
    if directory:
        tmp.mkdir(exist_ok=True)
    with _pending_lock:
        _pending.add(str(tmp))
    try:
        yield tmp
        if directory:
            path.mkdir(exist_ok=True)
            for f in sorted(tmp.iterdir()):
                os.replace(f, path / f.name)
            tmp.rmdir()
        else:
            os.replace(tmp, path)
    finally:
        with _pending_lock:
            _pending.discard(str(tmp))
        if tmp.exists():
            if tmp.is_dir():
                shutil.rmtree(tmp, ignore_errors=True)
            else:
                tmp.unlink()


# --- memory --------------------------------------------------------------------

def host_memory_available() -> Optional[int]:
    """Bytes of host memory available now (Linux MemAvailable), or None."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def device_memory_available() -> Optional[int]:
    """Free bytes on JAX's first device, or None when it does not say (CPU)."""
    import jax

    try:
        stats = jax.devices()[0].memory_stats()
    except Exception:  # backends without memory stats
        return None
    if not stats or not stats.get("bytes_limit"):
        return None
    return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))


def available_memory(on_device: bool = True) -> tuple:
    """``(bytes, where)``: the memory a request may use and its name.

    On a device that reports memory (GPU) the device's free memory, else
    the host's available memory; ``(None, ...)`` when neither is known.
    """
    if on_device:
        dev = device_memory_available()
        if dev is not None:
            return dev, "device"
    return host_memory_available(), "host"


def format_bytes(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1024 or unit == "PB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024.0
    return f"{n:.3g} PB"


def check_memory(estimate: float, what: str, *, on_device: bool = True) -> Optional[str]:
    """A refusal message when ``estimate`` bytes exceed what is available.

    Args:
      estimate: working-set estimate of the request, bytes.
      what: the request, for the message (e.g. "--seeds 100000000").
      on_device: whether the work runs on the accelerator.
    Returns:
      a one-line message, or None when the request fits (or memory is
      unknown).
    """
    avail, where = available_memory(on_device)
    if avail is None:
        return None
    limit = defaults.MEMORY_FRACTION * avail
    if estimate <= limit:
        return None
    return (f"{what} needs about {format_bytes(estimate)} of memory, more than the "
            f"{format_bytes(avail)} available on the {where}; ask for less")
