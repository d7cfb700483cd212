"""Generated C to a shared library: the compiler, the disk cache, DAQP's headers and library.

A library is keyed by the hash of its generated source, the CasADi version, the compiler and
its flags, so a changed graph compiles anew and an unchanged one loads from the cache. Builds
write their own temporary files and move the result in place atomically, so concurrent runs
never load a half-written library.
"""

from __future__ import annotations

import hashlib
import os
import re
import stat
import subprocess
import tempfile
import threading
import time
import warnings
from pathlib import Path

import casadi as ca

from ..errors import ConfigurationError
from ..toolchain import compiler as compiler  # where the engine and its users look for it

#: Bumped whenever the graph changes in a way the generated code's hash would not show.
GRAPH_VERSION = 3

# CasADi's generated call of a QP solver returns an error when the QP did not converge, which
# would abort the whole population map. The engine detects a failed QP from its solution (see
# compiled.qp), so the early return is taken out of the generated source.
_QP_FAILURE_RETURN = re.compile(r"if \(!d_qp\.success\) \{\s*return -\d+;\s*\}")
# When DAQP's setup fails (a QP whose data overflow, say), the generated call returns without
# freeing what the setup allocated: 944 bytes a call, measured. It frees it first (both frees are
# no-ops on what is already freed; the settings are the problem's own, static, and not freed).
_SETUP_FAILURE = re.compile(
    r"flag = setup_daqp\(&d->daqp,&d->work,&\(d->res\.setup_time\)\);\s*if \(flag<0\) return 1;"
)
_SETUP_FAILURE_FREED = (
    "flag = setup_daqp(&d->daqp,&d->work,&(d->res.setup_time));\n"
    "  if (flag<0) { d->work.settings = 0; free_daqp_ldp(&d->work); free_daqp_workspace(&d->work); return 1; }"
    " /* softprio_qp: nothing left allocated */"
)
# The QP's working memory is checked out of a static pool by functions that take no lock, and
# the population map runs on threads: the checkouts are wrapped in a spin lock, and the pool
# holds a slot per thread.
_CHECKOUT = re.compile(r"^int (casadi_f\d+)_checkout\(void\) \{", re.MULTILINE)
_RELEASE = re.compile(r"^void (casadi_f\d+)_release\(int mem\) \{", re.MULTILINE)
_LOCK = """#include <sched.h>
static volatile int softprio_pool_lock = 0;
#define SOFTPRIO_LOCK() while (__sync_lock_test_and_set(&softprio_pool_lock, 1)) sched_yield()
#define SOFTPRIO_UNLOCK() __sync_lock_release(&softprio_pool_lock)
"""
MAX_THREADS = 64


def _locked_checkout(match: re.Match[str]) -> str:
    name = match.group(1)
    return (
        f"int {name}_checkout_raw(void);\n"
        f"int {name}_checkout(void) {{ int m; SOFTPRIO_LOCK(); m = {name}_checkout_raw(); "
        "SOFTPRIO_UNLOCK(); return m; }\n"
        f"int {name}_checkout_raw(void) {{"
    )


def _locked_release(match: re.Match[str]) -> str:
    name = match.group(1)
    return (
        f"void {name}_release_raw(int mem);\n"
        f"void {name}_release(int mem) {{ SOFTPRIO_LOCK(); {name}_release_raw(mem); SOFTPRIO_UNLOCK(); }}\n"
        f"void {name}_release_raw(int mem) {{"
    )


# A persistent workspace (the exported controller, persistent=True): DAQP's workspace is set up
# at the first solve of a memory slot and kept; each later solve reads the new QP into it
# (update_ldp of the parts its setup formed, after resetting the working set: the same LDP a
# fresh setup forms, so the same solution), and the slot's free_mem gives it back. No allocation after it.
_PERSISTENT_SETUP = (
    "if (!d->softprio_ready) { /* softprio_qp: the first solve sets DAQP's workspace up, once */\n"
    "    flag = setup_daqp(&d->daqp,&d->work,&(d->res.setup_time));\n"
    "    if (flag<0) { d->work.settings = 0; free_daqp_ldp(&d->work); free_daqp_workspace(&d->work); return 1; }\n"
    "    d->softprio_ready = 1;\n"
    "  } else if (d->work.Rinv == 0 && d->work.RinvD != 0 && !softprio_diagonal(&d->daqp)) {\n"
    "    /* its first Hessian was diagonal, so DAQP kept 1/sqrt(H_ii) only, and this one is not:\n"
    "     * the workspace is set up again for it (this solve allocates, and says so) */\n"
    "    d->work.settings = 0; free_daqp_ldp(&d->work); free_daqp_workspace(&d->work); d->softprio_ready = 0;\n"
    "    softprio_resetups++;\n"
    "    flag = setup_daqp(&d->daqp,&d->work,&(d->res.setup_time));\n"
    "    if (flag<0) { d->work.settings = 0; free_daqp_ldp(&d->work); free_daqp_workspace(&d->work); return 1; }\n"
    "    d->softprio_ready = 1;\n"
    "  } else { /* ... and every later one reads its QP into it */\n"
    "    reset_daqp_workspace(&d->work);\n"
    "    if (d->work.Rinv == 0 && d->work.RinvD != 0) { /* a diagonal Hessian: its factor, as the setup forms it */\n"
    "      int i; for (i = 0; i < d->daqp.n; ++i) {\n"
    "        c_float hi = d->daqp.H[i * d->daqp.n + i] + d->work.settings->eps_prox;\n"
    "        if (hi <= 0) return 1;\n"
    "        hi = sqrt(hi); d->work.RinvD[i] = 1 / hi;\n"
    "        if (d->work.scaling != 0 && i < d->work.ms) d->work.scaling[i] = hi;\n"
    "      }\n"
    "    }\n"
    "    flag = update_ldp((d->work.Rinv ? UPDATE_Rinv : 0) + UPDATE_M + (d->work.v ? UPDATE_v : 0)\n"
    "                      + UPDATE_d + UPDATE_sense, &d->work); /* the parts its setup formed */\n"
    "    if (flag<0) return 1;\n"
    "    /* the equality rows (sense 5) into the working set: this DAQP's update_ldp copies the\n"
    "     * sense but activates nothing (its setup does), which left them out of every later solve */\n"
    "    if (d->work.n_active == 0) { flag = activate_constraints(&d->work); if (flag<0) return 1; }\n"
    "  }"
)
# DAQP keeps a Hessian that is diagonal at its setup as 1/sqrt(H_ii) alone (RinvD), and this
# DAQP's update_ldp cannot refactor it: a kept workspace recomputes that factor at each solve, and
# is set up again (allocating: counted in softprio_resetups) when a later Hessian is not diagonal.
_DIAGONAL = (
    "long softprio_resetups = 0; /* softprio_qp: kept workspaces set up again (a Hessian no longer diagonal) */\n"
    "static int softprio_diagonal(const DAQPProblem *qp) { /* as DAQP's setup tells it */\n"
    "  int i, j, n = qp->n;\n"
    "  for (i = 0; i < n; ++i) for (j = i + 1; j < n; ++j)\n"
    "    if (qp->H[i * n + j] > 1e-12 || qp->H[i * n + j] < -1e-12) return 0;\n"
    "  return 1;\n"
    "}\n"
)
_FREE_AFTER_SOLVE = re.compile(
    r"d->work\.settings = 0;\s*free_daqp_workspace\(&d->work\);\s*free_daqp_ldp\(&d->work\);"
)
_FREE_MEM = re.compile(r"void casadi_daqp_free_mem\(struct casadi_daqp_data\* d\) \{\s*\}")
_FREE_MEM_BODY = (
    "void casadi_daqp_free_mem(struct casadi_daqp_data* d) { /* softprio_qp: the kept workspace */\n"
    "  if (!d->softprio_ready) return;\n"
    "  d->work.settings = 0; free_daqp_ldp(&d->work); free_daqp_workspace(&d->work); d->softprio_ready = 0;\n}"
)
_DATA = re.compile(r"struct casadi_daqp_data \{\n")


def _persistent(source: str) -> str:
    """``source`` (with a freed failed setup) with DAQP's workspaces kept between solves."""
    freed = _SETUP_FAILURE_FREED.split("\n", 1)[0]
    start = source.count(freed)
    source = source.replace(_SETUP_FAILURE_FREED, _PERSISTENT_SETUP)
    source, kept = _FREE_AFTER_SOLVE.subn("/* softprio_qp: the workspace is kept for the next solve */", source)
    source, frees = _FREE_MEM.subn(_FREE_MEM_BODY.replace("\\", "\\\\"), source)
    source, includes = re.subn(
        r"#include <daqp/api\.h>",
        "#include <daqp/api.h>\n#include <daqp/utils.h>\n#include <daqp/auxiliary.h>\n"
        + _DIAGONAL.replace("\\", "\\\\"),
        source,
    )
    ready = "struct casadi_daqp_data {\n  int softprio_ready; /* softprio_qp: its workspace is set up */\n"
    source, fields = _DATA.subn(ready, source)
    if not (start == kept == frees == fields and includes == 1 and start > 0):
        raise ConfigurationError(
            f"CasADi {ca.CasadiMeta.version()} generates a DAQP call whose workspace this version cannot keep"
        )
    return source


def patch_qp(source: str, persistent: bool = False) -> str:
    """The generated source with a failed QP returning its point and thread-safe QP memory; with
    ``persistent``, each memory slot's DAQP workspace set up once and kept (no allocation after
    the first solve of each QP)."""
    source, failures = _QP_FAILURE_RETURN.subn("/* softprio_qp: a failed QP is told by its point */", source)
    source, setups = _SETUP_FAILURE.subn(_SETUP_FAILURE_FREED.replace("\\", "\\\\"), source)
    if persistent:
        source = _persistent(source)
    source, checkouts = _CHECKOUT.subn(_locked_checkout, source)
    source, releases = _RELEASE.subn(_locked_release, source)
    if failures == 0 or setups == 0 or checkouts == 0 or releases != checkouts:
        raise ConfigurationError(
            f"CasADi {ca.CasadiMeta.version()} generates a QP call this version of softprio_qp does not know"
        )
    return _LOCK + source


def _generate(functions: list[ca.Function], stem: str) -> str:
    gen = ca.CodeGenerator(f"{stem}.c", {"with_header": False})
    for fn in functions:
        gen.add(fn)
    with tempfile.TemporaryDirectory() as tmp:
        return Path(gen.generate(f"{tmp}{os.sep}")).read_text()  # no chdir: the process keeps its folder


#: The optimisation flags ``$SOFTPRIO_OPTIMISE`` may name (unset: ``-O3``). The test suite builds
#: at ``-O1`` (``tests/conftest.py``): about half the compile time, the same IEEE arithmetic
#: (no fast-math flag at any level), slower code.
OPTIMISE_LEVELS = ("-O0", "-O1", "-O2", "-O3", "-Os")


def default_optimise() -> str:
    """``$SOFTPRIO_OPTIMISE``, else ``-O3``.

    Raises:
        ConfigurationError: For a value not in :data:`OPTIMISE_LEVELS` (listing them).
    """
    level = os.environ.get("SOFTPRIO_OPTIMISE", "-O3")
    if level not in OPTIMISE_LEVELS:
        raise ConfigurationError(f"$SOFTPRIO_OPTIMISE is {level!r}; it may be one of {', '.join(OPTIMISE_LEVELS)}")
    return level


def build_library(
    functions: list[ca.Function],
    stem: str,
    cache: Path,
    optimise: str | None = None,
    with_qp: bool = False,
    persistent: bool = False,
) -> tuple[Path, bool, float]:
    """Generate C for ``functions`` and compile it, or find it in ``cache``.

    Args:
        functions: What the library exports, by name.
        stem: File name of the source and library.
        cache: Cache folder.
        optimise: The compiler's optimisation flag (``None``: :func:`default_optimise`).
        with_qp: The graph calls DAQP: link it and let a failed QP return its point.
        persistent: Keep each QP's DAQP workspace between calls (:func:`patch_qp`), as the C
            export does: no allocation after the first call.

    Returns:
        ``(library path, found in the cache, seconds spent compiling)``.

    Raises:
        ConfigurationError: When no C compiler is found, the generated QP call is not the one
            this version knows, or the compiler fails.
    """
    cc = compiler()
    if cc is None:
        raise ConfigurationError("the casadi backend needs a C compiler (gcc, cc or clang, or $CC)")
    source = _generate(functions, stem)
    flags = [optimise or default_optimise(), "-fPIC", "-shared"]
    libraries = ["-lm"]
    if with_qp:
        source = patch_qp(source, persistent)
        root = Path(ca.__file__).parent
        flags += [f"-I{root / 'include'}", f"-DCASADI_MAX_NUM_THREADS={MAX_THREADS}"]
        libraries = [str(root / "libdaqpstat.a"), "-lm"]
    key = hashlib.sha256(
        "\n".join([str(GRAPH_VERSION), ca.CasadiMeta.version(), cc, " ".join(flags), source]).encode()
    ).hexdigest()[:20]
    folder = usable_cache(cache) / "casadi" / key
    library = folder / f"{stem}.so"
    if library.exists() and _trusted(library) and _intact(library):
        return library, True, 0.0
    start = time.perf_counter()
    _compile(cc, flags, libraries, source, folder, stem, library)
    return library, False, time.perf_counter() - start


def _compile(
    cc: str, flags: list[str], libraries: list[str], source: str, folder: Path, stem: str, library: Path
) -> None:
    """Compile ``source`` into ``library`` in ``folder``, atomically (a half-written file is never
    seen), its checksum first; the source is kept beside it."""
    folder.mkdir(parents=True, exist_ok=True)
    _remove_orphans(folder)
    tag = f"{os.getpid()}.{threading.get_ident()}"  # concurrent builds never share a file
    c_file = folder / f"{stem}.{tag}.c"
    partial = folder / f"{stem}.{tag}.so"
    checksum = folder / f"{stem}.{tag}.sha256"
    try:
        c_file.write_text(source)
        result = subprocess.run(
            [cc, *flags, str(c_file), "-o", str(partial), *libraries], capture_output=True, text=True, check=False
        )
        if result.returncode != 0:
            raise ConfigurationError(f"compiling the rollout with {cc} failed:\n{result.stderr[-2000:]}")
        checksum.write_text(_digest(partial))
        os.replace(checksum, library.with_suffix(".sha256"))  # the checksum first, then the library
        os.replace(partial, library)  # atomic: concurrent runs never load a half-written file
        os.replace(c_file, folder / f"{stem}.c")  # the source, kept beside the library
    finally:
        for leftover in (c_file, partial, checksum):  # an error or a signal leaves nothing behind
            leftover.unlink(missing_ok=True)


def usable_cache(cache: Path) -> Path:
    """``cache``, or a private one when it cannot be written or is not this user's: a
    read-only, foreign or group/world-writable cache is never built into or loaded from."""
    try:
        cache.mkdir(parents=True, exist_ok=True)
        if os.access(cache, os.W_OK) and _trusted(cache):
            return cache
    except OSError:
        pass
    private = Path(tempfile.gettempdir()) / f"softprio_qp-cache-{os.getuid()}"
    private.mkdir(mode=0o700, parents=True, exist_ok=True)
    if not _trusted(private):
        raise ConfigurationError(f"neither {cache} nor {private} is a cache this user alone can write")
    warnings.warn(f"compile cache {cache} is not usable (read-only or not yours): using {private}", stacklevel=3)
    return private


def _trusted(path: Path) -> bool:
    """Owned by this user and not writable by others (what a library is loaded from must be)."""
    try:
        info = path.stat()
    except OSError:
        return False
    return info.st_uid == os.getuid() and not info.st_mode & (stat.S_IWGRP | stat.S_IWOTH)


def _remove_orphans(folder: Path) -> None:
    """Remove the temporary files of builds whose process is gone (a killed build)."""
    for leftover in folder.glob("*.*.*.*"):  # stem.PID.THREAD.suffix
        parts = leftover.name.split(".")
        if len(parts) >= 4 and parts[-3].isdigit() and not _alive(int(parts[-3])):
            leftover.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _intact(library: Path) -> bool:
    """Whether a cached library is the one that was built: its checksum, recorded at build
    time, still matches (a truncated or altered file is rebuilt, not loaded)."""
    recorded = library.with_suffix(".sha256")
    try:
        return recorded.read_text().strip() == _digest(library)
    except OSError:
        return False
