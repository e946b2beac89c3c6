#!/usr/bin/env python3
"""Writes docs/foxglove-layout.json, the Foxglove layout for `pivotrig ... --live` and for
a run's bag/ (built with foxglove-sdk's foxglove.layouts, the 'live' extra).

    .venv/bin/python docs/foxglove_layout.py          # rewrite the layout
    .venv/bin/python docs/foxglove_layout.py --check  # exit 1 if the file is stale

Tabs: the four pivots (setpoint, estimate, truth against the +-135 deg arc ends, drawn by
a user script from each setpoint message), the path from /robot/odom, the drive commands
with /joy and a Teleop pad (sitl --live: up/down drive, left/right strafe in crab),
diagnostics, and the firmware's parameters (sitl --live).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import foxglove.layouts as fl

OUT = Path(__file__).resolve().parent / "foxglove-layout.json"
ARC_END_RAD = math.radians(135.0)  # the pivot's hard arc: +-135 deg from straight ahead
ARC_TOPIC = "/foxglove_script/arc_ends"
TELEOP_HZ = 20.0  # well above 1 / FS_LINK_MS (250 ms): a held button never trips link loss

ARC_SCRIPT = f"""// The pivots' arc ends (+-135 deg = +-{ARC_END_RAD:.4f} rad), one sample per setpoint
// message, so the pivot plots can draw them as lines.
import {{ Input }} from "./types";

type Output = {{ upper: number; lower: number }};

export const inputs = ["/pivot/setpoint"];
export const output = "{ARC_TOPIC}";

export default function script(event: Input<"/pivot/setpoint">): Output {{
  return {{ upper: {ARC_END_RAD:.6f}, lower: -{ARC_END_RAD:.6f} }};
}}
"""


def _series(path: str, label: str, color: str, **kw: object) -> fl.PlotSeries:
    return fl.PlotSeries(value=path, label=label, color=color, enabled=True,
                         timestamp_method="headerStamp", **kw)


def pivot_plot(i: int) -> fl.PlotPanel:
    return fl.PlotPanel(title=f"pivot {i + 1} (rad)", config=fl.PlotConfig(
        paths=[
            _series(f"/pivot/setpoint.position[{i}]", "setpoint", "#1f77b4"),
            _series(f"/pivot/estimate.position[{i}]", "estimate", "#ff7f0e"),
            _series(f"/pivot/truth.position[{i}]", "truth", "#2ca02c"),
            _series(f"{ARC_TOPIC}.upper", "+135 deg", "#d62728", line_style="dashed"),
            _series(f"{ARC_TOPIC}.lower", "-135 deg", "#d62728", line_style="dashed"),
        ],
        min_y_value=-2.6, max_y_value=2.6, show_legend=True, legend_display="floating",
        is_synced=True, y_axis_label="rad"))


def layout() -> fl.Layout:
    pivots = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=fl.SplitContainer(direction="row", items=[
            fl.SplitItem(content=pivot_plot(i)), fl.SplitItem(content=pivot_plot(i + 1))]))
        for i in (0, 2)])
    path = fl.PlotPanel(title="path from /robot/odom (m)", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value="/robot/odom.pose.pose.position.y", label="path",
                             color="#9467bd", enabled=True)],
        x_axis_val="custom", x_axis_path=fl.PlotXAxisPath(
            value="/robot/odom.pose.pose.position.x", enabled=True),
        time_range="all", axis_scales_mode="lockedScales", x_axis_label="x (m)",
        y_axis_label="y (m)"))
    drive = fl.PlotPanel(title="drive commands [-1, 1]", config=fl.PlotConfig(
        paths=[_series(f"/drive/command.velocity[{i}]", f"drive_{i + 1}", color)
               for i, color in enumerate(("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728"))],
        min_y_value=-1.05, max_y_value=1.05, show_legend=True, is_synced=True))
    joy = fl.PlotPanel(title="/joy as sent [x, y, r]", config=fl.PlotConfig(
        paths=[_series(f"/joy.axes[{i}]", name, color)
               for i, (name, color) in enumerate(zip("xyr", ("#1f77b4", "#ff7f0e",
                                                             "#2ca02c")))],
        min_y_value=-1.05, max_y_value=1.05, show_legend=True, is_synced=True))
    # Twist -> sticks (io/live.py twist_axes): linear.x is y (forward), -linear.y is x
    # (right), so up/down drive and left/right strafe in crab; +-1 is a full stick
    teleop = fl.TeleopPanel(title="teleop (/cmd_vel)", config=fl.TeleopConfig(
        topic="/cmd_vel", publish_rate=TELEOP_HZ,
        up_button=fl.TeleopButton(field="linear-x", value=1.0),
        down_button=fl.TeleopButton(field="linear-x", value=-1.0),
        left_button=fl.TeleopButton(field="linear-y", value=1.0),
        right_button=fl.TeleopButton(field="linear-y", value=-1.0),
        stop_button=fl.TeleopButton(field="linear-x", value=0.0),
        auto_send_stop_on_release=True))
    diagnostics = fl.SplitContainer(direction="row", items=[
        fl.SplitItem(content=fl.DiagnosticsSummaryPanel(config=fl.DiagnosticsSummaryConfig(
            topic_to_render="/diagnostics"))),
        fl.SplitItem(content=fl.DiagnosticsDetailPanel(config=fl.DiagnosticsDetailConfig(
            topic_to_render="/diagnostics"))),
    ])
    return fl.Layout(
        content=fl.TabContainer(tabs=[
            fl.TabItem(title="pivots", content=pivots),
            fl.TabItem(title="path", content=path),
            fl.TabItem(title="drive", content=fl.SplitContainer(direction="column", items=[
                fl.SplitItem(content=drive), fl.SplitItem(content=fl.SplitContainer(
                    direction="row", items=[fl.SplitItem(content=joy, proportion=3),
                                            fl.SplitItem(content=teleop)]))])),
            fl.TabItem(title="diagnostics", content=diagnostics),
            fl.TabItem(title="parameters", content=fl.ParametersPanel()),
        ]),
        user_scripts={"arc_ends": fl.UserScript(name="arc ends", source_code=ARC_SCRIPT)},
    )


def text() -> str:
    return json.dumps(json.loads(layout().to_json()), indent=2) + "\n"


def main(argv: list[str]) -> int:
    if "--check" in argv:
        if not OUT.exists() or OUT.read_text() != text():
            print(f"{OUT} is stale: run {Path(__file__).name}", file=sys.stderr)
            return 1
        return 0
    OUT.write_text(text())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
