"""The compiled-kernel cache is verified before a library is loaded (issue 18's security item,
issue 20 point 7): a cached library whose SHA-256 is not the one recorded at its compile, that
is group/world-writable, whose record names other compile options or that has no record is
not loaded but compiled again, with one line on stderr saying why; a compile says so on stderr.
Real files in a temporary cache, a real C compiler (skipped without one), fresh processes for
the loads (a library once loaded stays mapped in a process)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from supercav.tdgpm.kernels import _compiler

pytestmark = [pytest.mark.skipif(_compiler() is None, reason="no C compiler"),
              pytest.mark.slow]  # compiles: out of the quick loop (-m "not slow")

_BUILD = """
import json
import casadi as ca
from supercav.tdgpm.kernels import Block, assemble
import numpy as np
v, d, p = ca.SX.sym("v", 2), ca.SX.sym("d", 1), ca.SX.sym("p", 1)
fn = ca.Function("k_test_cache", [v, d, p], [ca.vertcat(ca.sin(v[0]) * v[1] * p, v[0] ** 3 + d)])
nlp = assemble([Block("t", fn, np.array([[0, 1]]), np.array([[0.5]]))], 2, 1, jit=True)
print(json.dumps({"n": nlp.n_compiled, "g": float(nlp.g([0.3, 0.7], [1.5])[0])}))
"""


def _run(cache):
    out = subprocess.run([sys.executable, "-c", _BUILD], capture_output=True, text=True,
                         env=dict(os.environ, SUPERCAV_CACHE=str(cache)), timeout=600,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1]), out.stderr


@pytest.fixture()
def cache(tmp_path):
    res, err = _run(tmp_path)
    assert res["n"] == 1
    assert "compiling 2 kernels (once per machine" in err  # the compile is visible
    return tmp_path


def _files(cache):
    libs = sorted((cache / "kernels").glob("k_*.so"))
    assert len(libs) == 2 and all(f.with_suffix(".json").is_file() for f in libs)
    return libs


def test_a_verified_cache_is_loaded_silently(cache):
    libs = _files(cache)
    for f in libs:
        rec = json.loads(f.with_suffix(".json").read_text())
        assert len(rec["source_sha256"]) == 64 and len(rec["library_sha256"]) == 64
        assert f.stat().st_mode & 0o077 == 0  # the user's alone
    stamp = [f.stat().st_mtime_ns for f in libs]
    res, err = _run(cache)
    assert res["n"] == 1 and err == ""  # loaded, nothing compiled, nothing said
    assert [f.stat().st_mtime_ns for f in libs] == stamp


@pytest.mark.parametrize("tamper", ["bytes", "group_writable", "record_flags", "no_record",
                                    "foreign_owner"])
def test_a_tampered_cache_file_is_not_loaded(cache, tamper):
    if tamper == "foreign_owner" and os.getuid() != 0:
        pytest.skip("giving a file to another user needs root")
    libs = _files(cache)
    ref, _ = _run(cache)
    f = libs[0]
    rec_path = f.with_suffix(".json")
    if tamper == "bytes":  # a changed library (same size, still an ELF file)
        data = bytearray(f.read_bytes())
        data[-1] ^= 0xFF
        f.write_bytes(bytes(data))
    elif tamper == "group_writable":
        os.chmod(f, 0o664)
    elif tamper == "foreign_owner":
        os.chown(f, os.getuid() + 4242, -1)
    elif tamper == "record_flags":
        rec = json.loads(rec_path.read_text())
        rec["flags"] = ["-O3"]
        rec_path.write_text(json.dumps(rec))
    else:
        rec_path.unlink()
    res, err = _run(cache)
    assert "cached kernel not loaded" in err and f.stem in err  # says why, once
    assert err.count("cached kernel not loaded") == 1
    assert "compiling 1 kernel " in err  # compiled again, the untouched one loaded
    assert res == ref
    # the rebuilt entry verifies again
    rec = json.loads(rec_path.read_text())
    import hashlib

    assert hashlib.sha256(f.read_bytes()).hexdigest() == rec["library_sha256"]
    assert f.stat().st_mode & 0o077 == 0
    res, err = _run(cache)
    assert res == ref and err == ""
