"""tools/bench_warp.py's one-shot safety: a failed warp warm-up tries the next graph mode, and
an engine that fails at a batch is recorded without losing the other's numbers."""
import pytest


class _FakeResult:
    n_ticks, compile_time, run_time = 5, 0.1, 0.2


class _FakeWarp:
    """Stands in for WarpBackend: its warm-up fails in the graph modes named in `fails`."""

    def __init__(self, mode: str, fails: set[str]):
        self.mode, self.fails, self.device = mode, fails, "cpu"

    def settings(self):
        return dict(graph_mode=self.mode)

    def simulate_batch(self, *args, **kwargs):
        if self.mode in self.fails:
            raise RuntimeError(f"capture failed\nlast line for {self.mode}")
        return _FakeResult()


@pytest.fixture
def bench(load_tool):
    return load_tool("bench_warp")


def _run_warm_up(bench, monkeypatch, modes, fails):
    a = bench._args(["--batch", "2", "--duration", "0.1", "--graph-mode", *modes])
    monkeypatch.setattr(bench, "_backend", lambda a, engine, mode=None: _FakeWarp(mode, fails))  # under _build
    bes = {"warp": _FakeWarp(modes[0], fails)}
    out = {"settings": {}}
    return bench._warm_up(a, bes, out, lambda: None), bes, out


def test_warm_up_falls_back_to_the_next_graph_mode(bench, monkeypatch):
    ok, bes, out = _run_warm_up(bench, monkeypatch, ["auto", "warp_staged", "none"], {"auto"})
    assert ok and bes["warp"].mode == "warp_staged"
    assert out["warmup"]["graph_mode"] == "warp_staged" and out["settings"]["warp"]["graph_mode"] == "warp_staged"
    assert out["warp_failures"] == [dict(stage="warm-up", graph_mode="auto",
                                         error="RuntimeError: last line for auto")]


def test_warm_up_reports_when_every_mode_fails(bench, monkeypatch):
    ok, _, out = _run_warm_up(bench, monkeypatch, ["auto", "none"], {"auto", "none"})
    assert not ok and [f["graph_mode"] for f in out["warp_failures"]] == ["auto", "none"]
    assert "warmup" not in out


def test_unknown_graph_mode_is_refused_by_name(bench, capsys):
    with pytest.raises(SystemExit):
        bench._args(["--graph-mode", "auto", "sideways"])
    assert "--graph-mode sideways" in capsys.readouterr().err
