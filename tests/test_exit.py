"""The command-line process skips the interpreter's teardown (rcam_bench.cli._exit_now), and loses
nothing by it: its exit code, its output, every exit handler and finalizer of the command."""

from __future__ import annotations

import subprocess
import sys
import textwrap


def _run(body: str, tmp_path) -> subprocess.CompletedProcess:
    """Run ``body`` as the command of rcam-bench's main(), in a process of its own."""
    script = tmp_path / "command.py"
    script.write_text("import atexit, sys, weakref\nfrom rcam_bench import cli\n\n"
                      "def command(**how):  # main() calls app(prog_name=..., standalone_mode=False)\n"
                      + textwrap.indent(textwrap.dedent(body).strip() + "\n", "    ")
                      + "\ncli.app = command\nsys.argv = ['rcam-bench']\ncli.main()\n")
    return subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120,
                          cwd=tmp_path)


def test_the_exit_code_and_all_output_survive(tmp_path):
    done = _run("""
        import typer
        for i in range(20000):
            typer.echo(f"line {i}")
        typer.echo("to stderr", err=True)
        raise SystemExit(3)
    """, tmp_path)
    assert done.returncode == 3
    lines = done.stdout.splitlines()
    assert len(lines) == 20000 and lines[-1] == "line 19999"
    assert done.stderr.strip() == "to stderr"


def test_exit_handlers_and_finalizers_of_the_command_run_first(tmp_path):
    done = _run(f"""
        class Resource:
            pass
        keep = Resource()
        sys.modules["__main__"].keep = keep  # alive to the end: only the exit runs its finalizer
        weakref.finalize(keep, lambda: open({str(tmp_path / "finalized")!r}, "w").write("ok"))
        atexit.register(lambda: open({str(tmp_path / "handled")!r}, "w").write("ok"))
    """, tmp_path)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "finalized").read_text() == "ok" and (tmp_path / "handled").read_text() == "ok"


def test_an_exception_out_of_the_command_exits_1_with_its_traceback(tmp_path):
    done = _run("""
        raise RuntimeError("boom")
    """, tmp_path)
    assert done.returncode == 1
    assert "RuntimeError: boom" in done.stderr
