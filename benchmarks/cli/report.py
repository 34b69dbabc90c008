"""``fdd-bench report DIR`` (markdown and PNG of a sweep) and ``fdd-bench compare DIR1 DIR2``."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from benchmarks.report import Sweep, fault_table, markdown_table, smallest_detectable
from benchmarks.results import check_output


def add_parser(sub: argparse._SubParsersAction) -> None:
    report = sub.add_parser("report", help="markdown tables and PNG plots of a sweep folder")
    report.set_defaults(func=cmd_report)
    report.add_argument("folder", type=Path, metavar="DIR", help="a folder written by fdd-bench sweep")
    report.add_argument("--out", type=Path, default=None, metavar="DIR", help="where to write (default DIR/report)")
    compare = sub.add_parser("compare", help="two sweeps side by side (per env, agent, SNR, magnitude and fault)")
    compare.set_defaults(func=cmd_compare)
    compare.add_argument("folders", type=Path, nargs=2, metavar="DIR")
    compare.add_argument("--out", type=Path, default=None, metavar="FILE", help="also write the markdown here")


def _slug(*parts: object) -> str:
    return re.sub(r"[^A-Za-z0-9.=-]+", "_", "-".join(str(p) for p in parts)).strip("_")


def _snr(snr: float | None) -> str:
    return "default SNR" if snr is None else f"SNR {snr:g} dB"


def write_report(folder: Path, out: Path) -> Path:
    """Write ``report.md`` and its PNGs to ``out``; returns the markdown's path."""
    sweep = Sweep(folder)
    out.mkdir(parents=True, exist_ok=True)
    groups = sorted(sweep.runs, key=lambda g: (g[0], g[2] is not None, g[2] or 0, g[1]))
    lines = _header(sweep, folder)
    for env in dict.fromkeys(g[0] for g in groups):
        lines += _env_section(sweep, env, [g for g in groups if g[0] == env], out)
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def _header(sweep: Sweep, folder: Path) -> list[str]:
    """The title, the sweep's settings, how to read the delays, and the failed tasks."""
    s = sweep.settings
    lines = [
        f"# Sweep report: {folder}",
        "",
        f"Envs {', '.join(s['envs'])}; agents {', '.join(s['agents'])}; {s['seeds']} seeds (root {s['root_seed']}); "
        f"magnitudes x{', x'.join(f'{m:g}' for m in s['magnitudes'])}; env parameters {s['env_params'] or 'default'}.",
        "Delays in samples; `delay / oracle` is the median of each run's detection run length over the oracle "
        "bound's at the variant's false-alarm rate (`<=`: no false alarm seen, an upper bound).",
        "",
    ]
    if sweep.failed:
        lines += [f"**{len(sweep.failed)} tasks failed**, e.g. `{sweep.failed[0]['error']}`", ""]
    return lines


def _env_section(sweep: Sweep, env: str, groups: list, out: Path) -> list[str]:
    """One env: per SNR its fault tables and plots, then the error bars per magnitude."""
    from benchmarks.report_plots import mse_bars

    lines = [f"## {env}"]
    for snr in dict.fromkeys(g[2] for g in groups):
        lines += _snr_section(sweep, env, snr, [g for g in groups if g[2] == snr], out)
    for magnitude in sweep.magnitudes:
        png = mse_bars(sweep, env, magnitude, out / f"mse-{_slug(env, magnitude)}.png")
        if png:
            lines += [f"![mean squared delay and error]({png.name})", ""]
    return lines


def _snr_section(sweep: Sweep, env: str, snr: float | None, groups: list, out: Path) -> list[str]:
    """One env at one SNR: per magnitude each agent's fault table and the trade-off plot, then
    the magnitude plot and the smallest magnitude each agent detects."""
    from benchmarks.report_plots import magnitude_plot, trade_off_plot

    lines: list[str] = []
    for magnitude in sweep.magnitudes:
        for group in groups:
            rows = fault_table(sweep, group, magnitude)
            lines += [
                f"### {group[1]}, {_snr(snr)}, magnitude x{magnitude:g}",
                "",
                markdown_table(rows, exact=sweep.gamma(group)[1]),
                "",
            ]
        png = trade_off_plot(sweep, env, snr, magnitude, out / f"tradeoff-{_slug(env, snr, magnitude)}.png")
        if png:
            lines += [f"![delay vs false-alarm rate]({png.name})", ""]
    png = magnitude_plot(sweep, env, snr, out / f"magnitude-{_slug(env, snr)}.png")
    if png:
        lines += [f"![delay and accuracy vs magnitude]({png.name})", ""]
        lines += [f"Smallest magnitude (x default) detected in every run, {_snr(snr)}:", ""]
        lines += _smallest_table({g[1]: smallest_detectable(sweep, g) for g in groups})
        lines.append("")
    return lines


def _smallest_table(table: dict[str, dict[str, float | None]]) -> list[str]:
    """Agents by faults: the smallest magnitude detected in every run (ND: none)."""
    names = list(dict.fromkeys(n for v in table.values() for n in v))
    lines = ["| agent | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for agent, found in table.items():
        lines.append(
            f"| {agent} | " + " | ".join("ND" if found.get(n) is None else f"{found[n]:g}" for n in names) + " |"
        )
    return lines


def cmd_report(args: argparse.Namespace) -> int:
    from rich.console import Console

    out = check_output(args.out or args.folder / "report", "--out", folder=True)
    path = write_report(args.folder, out)
    Console(stderr=True).print(f"wrote {path} and its figures")
    return 0


def compare_markdown(a: Path, b: Path) -> str:
    """Both sweeps' rows side by side where env, agent, SNR, magnitude and fault match."""
    sweeps = Sweep(a), Sweep(b)
    sa, sb = sweeps[0].settings, sweeps[1].settings
    differ = "; ".join(f"{k} {sa[k]} / {sb.get(k)}" for k in sa if sa[k] != sb.get(k))
    lines = [
        f"A = {a}, B = {b}" + (f" (settings that differ: {differ})" if differ else ""),
        "",
        "| env | agent | SNR | magnitude | fault | detected A / B | delay A / B | accuracy % A / B | false-alarm rate A / B |",
        "|" + "---|" * 9,
    ]
    magnitudes = sorted(set(sweeps[0].magnitudes) & set(sweeps[1].magnitudes))
    compared = 0
    for group in sorted(set(sweeps[0].runs) & set(sweeps[1].runs), key=str):
        for magnitude in magnitudes:
            ra, rb = ({r["scenario"]: r for r in fault_table(s, group, magnitude)} for s in sweeps)
            for name in (n for n in ra if n in rb and (n != "healthy" or magnitude == magnitudes[0])):
                x, y = ra[name], rb[name]
                rate = f"{x['false_alarm_rate'] or 0:.2e} / {y['false_alarm_rate'] or 0:.2e}"
                if name == "healthy":
                    cells = ["-", "-", "-", rate]
                else:
                    cells = [
                        f"{x['detected_runs']}/{x['runs']} / {y['detected_runs']}/{y['runs']}",
                        f"{_num(x['detection_delay'])} / {_num(y['detection_delay'])}",
                        f"{x['diagnostic_accuracy']:.1f} / {y['diagnostic_accuracy']:.1f}",
                        rate,
                    ]
                compared += 1
                lines.append(
                    f"| {group[0]} | {group[1]} | {_snr(group[2])} | x{magnitude:g} | {name} | "
                    + " | ".join(cells)
                    + " |"
                )
    if not compared:
        raise ValueError(f"{a} and {b} share no env, agent and SNR to compare")
    return "\n".join(lines)


def _num(value: float | None) -> str:
    return "ND" if value is None else f"{value:.1f}"


def cmd_compare(args: argparse.Namespace) -> int:
    check_output(args.out, "--out")
    text = compare_markdown(*args.folders)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    return 0
