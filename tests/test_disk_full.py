"""A full disk: on a small tmpfs (mounted in a private mount namespace, `unshare`; as root, or as a user
where user namespaces are allowed) a command ends with a clear error naming the file and exit 4, leaves
nothing half-written, and completes once space is freed."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys

from synthetic_bop import make_dataset


def _in_small_disk(mount: str, script: str) -> subprocess.CompletedProcess:
    """`script` (sh) in a mount namespace of its own with a 64 KiB tmpfs at `mount`."""
    ns = ["unshare", "--mount"] if os.geteuid() == 0 else ["unshare", "--map-root-user", "--mount"]
    body = f"mount -t tmpfs -o size=64k tmpfs {shlex.quote(mount)} && {script}"
    return subprocess.run([*ns, "sh", "-c", body], capture_output=True, text=True, timeout=600)


def test_validate_on_a_full_disk_exits_4_naming_the_file_writes_nothing_and_completes_once_space_is_freed(tmp_path):
    data = make_dataset(tmp_path / "data", n_scenes=1, n_views=2, size=(320, 256), split="test", n_instances=3, seed=4)
    disk = tmp_path / "disk"
    disk.mkdir()
    cmd = (f"{shlex.quote(sys.executable)} -m binsight.cli.main validate --data {shlex.quote(str(data))} --oracle-only "
           f"--out {shlex.quote(str(disk / 'report'))} --set validate.min_visib_fract=0.3")
    r = _in_small_disk(str(disk), f"{cmd}; echo rc=$?; ls -A {shlex.quote(str(disk))}; echo ---; "
                                  f"mount -o remount,size=8m {shlex.quote(str(disk))} && {cmd} >/dev/null 2>&1; "
                                  f"echo rc=$?; ls -A {shlex.quote(str(disk / 'report'))}; echo ---; "
                                  f"ls -A {shlex.quote(str(disk))}")
    assert r.returncode == 0, r.stderr
    full, freed, after = r.stdout.split("---\n")
    # Nothing on the disk after it but the finished scenes kept for the resume (each file whole).
    assert "rc=4" in full and full.strip().split("rc=4")[1].split() in ([], [".report.scenes"])
    assert f"{disk / 'report'}/" in r.stderr and "No space left on device" in r.stderr
    assert "Traceback" not in r.stderr
    assert freed.startswith("rc=0") and "index.html" in freed and "summary.json" in freed
    assert ".partial" not in freed
    assert after.split() == ["report"]  # the kept scenes went with the report written


def test_generate_on_a_full_disk_exits_4_naming_the_file(tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    cmd = (f"{shlex.quote(sys.executable)} -m binsight.cli.main generate --out {shlex.quote(str(disk / 'data'))} "
           "--scenes 1 --set generate.part=bracket")
    r = _in_small_disk(str(disk), f"{cmd}; echo rc=$?")
    assert r.stdout.strip().endswith("rc=4"), (r.stdout[-1000:], r.stderr[-2000:])
    assert str(disk / "data") in r.stderr and "No space left on device" in r.stderr and "Traceback" not in r.stderr
