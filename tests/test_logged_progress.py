"""LoggedProgress: plain lines into a log, where rich's bar would print nothing."""

import io

from rich.console import Console

from common.logged_progress import LoggedProgress


def _log(width: int = 120) -> Console:
    """A console writing into a string, as into a log file: no terminal."""
    return Console(file=io.StringIO(), force_terminal=False, width=width)


def _lines(console: Console) -> list[str]:
    return [line.strip() for line in console.file.getvalue().splitlines() if line.strip()]


def test_without_a_terminal_it_prints_the_first_step_the_completion_and_nothing_between():
    console = _log()
    with LoggedProgress(console=console, every_s=3600.0) as progress:
        task = progress.add_task("clone-1 on 2 file(s)", total=4)
        for _ in range(4):
            progress.advance(task)
        progress.update(task, completed=4)  # a second report of the end prints nothing
    logged = [line for line in _lines(console) if "clone-1" in line and "(" in line]
    assert logged[0].startswith("clone-1 on 2 file(s): 1/4 (")
    assert logged[1].startswith("clone-1 on 2 file(s): 4/4 (")
    assert len([line for line in logged if line.endswith("min)")]) == 2


def test_lines_come_again_once_the_interval_has_passed():
    console = _log()
    with LoggedProgress(console=console, every_s=0.0) as progress:
        task = progress.add_task("flights", total=10)
        for _ in range(3):
            progress.advance(task)
    assert [line.split(" (")[0] for line in _lines(console) if line.endswith("min)")] == [
        "flights: 1/10",
        "flights: 2/10",
        "flights: 3/10",
    ]


def test_a_long_label_stays_one_line_in_a_narrow_log():
    console = _log(width=40)
    label = "td-dueling.safetensors: dueling TD + cloning loss on 4 file(s)"
    with LoggedProgress(console=console, every_s=3600.0) as progress:
        progress.advance(progress.add_task(label, total=17000))
    assert f"{label}: 1/17000 (0.0 min)" in console.file.getvalue().splitlines()


def test_on_a_terminal_it_is_the_plain_rich_bar():
    console = Console(file=io.StringIO(), force_terminal=True, width=120)
    with LoggedProgress(console=console, every_s=0.0) as progress:
        task = progress.add_task("flights", total=2)
        progress.advance(task)
        progress.advance(task)
    assert not any(line.endswith("min)") for line in _lines(console))
