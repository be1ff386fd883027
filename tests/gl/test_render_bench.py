"""The pass benchmark runs (tiny sizes) and prints one line per pass."""

from __future__ import annotations

from compositor.gl import bench


def test_bench_prints_every_pass(capsys):
    bench.main(
        [
            "--width",
            "64",
            "--height",
            "48",
            "--drops",
            "200",
            "--droplets",
            "50",
            "--subframes",
            "4",
            "--repeat",
            "1",
        ]
    )
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("renderer: ") and "64x48" in out[0]
    names = [line.split("  ")[0] for line in out[1:]]
    assert len(names) == 6 and all("ms" in line for line in out[1:])
    assert any(n.startswith("composite_encoded") for n in names)
