"""``trackcoach track``: list the bundled tracks, show one (figures and a plan view), build one from survey data."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from study.cli.options import CliError

if TYPE_CHECKING:
    from tracks.geometry import Track


def configure(name: str, parser: argparse.ArgumentParser) -> None:
    from tracks import DEFAULT_TRACK

    parser.description = "List, show and build race tracks."
    sub = parser.add_subparsers(dest="track_command", required=True, metavar="ACTION")
    p = sub.add_parser("list", help="list the bundled tracks")
    p.set_defaults(func=_list)
    p = sub.add_parser("show", help="print a track's figures and write its plan view PNG")
    p.add_argument("name", nargs="?", default=DEFAULT_TRACK,
                   help="bundled track name, or path of a .toml or TUM .csv track file")
    p.add_argument("--png", help="plan view file (default: NAME.png)")
    p.set_defaults(func=_show)
    p = sub.add_parser("build", help="build a track from survey data")
    p.add_argument("name", help="track to build (thunderhill_west)")
    p.add_argument("--from", dest="source", required=True, help="folder of survey files")
    p.add_argument("--out", help="output folder (default: the bundled tracks folder)")
    p.set_defaults(func=_build)


def _summary(track: Track) -> list[str]:
    s = np.arange(0.0, track.length_m, 1.0)
    wl, wr = track.widths(s)
    width = wl + wr
    z = track.elevation(s)
    corners = track.corners()
    return [
        f"track      {track.name}",
        f"source     {track.source}",
        f"length     {track.length_m:.1f} m",
        f"width      {width.min():.1f} to {width.max():.1f} m (mean {width.mean():.1f} m)",
        f"elevation  {z.min():.1f} to {z.max():.1f} m (range {z.max() - z.min():.1f} m)",
        f"corners    {len(corners)}",
        f"friction   track {track.mu_track:g}, off track {track.mu_offtrack:g}",
    ]


def _list(args: argparse.Namespace) -> int:
    from tracks import DEFAULT_TRACK
    from tracks.catalog import list_tracks, load_track

    for name in list_tracks():
        track = load_track(name)
        default = "  (default)" if name == DEFAULT_TRACK else ""
        print(f"{name:20s} {track.length_m / 1000:6.3f} km  {track.source}{default}")
    return 0


def _show(args: argparse.Namespace) -> int:
    import mujoco

    from study.analysis.figures import plan_view
    from tracks.catalog import load_track
    from tracks.heightfield import build_heightfield

    track = load_track(args.name)
    print("\n".join(_summary(track)))
    field = build_heightfield(track)
    spec = mujoco.MjSpec()
    field.add_to_spec(spec)
    spec.compile()
    rows, cols = field.heights_m.shape
    print(f"terrain    MuJoCo height field {cols} x {rows} nodes at {field.cell_m:g} m, "
          f"{field.heights_m.min():.1f} to {field.heights_m.max():.1f} m")
    png = Path(args.png) if args.png else Path(f"{track.name}.png")
    plan_view(track, png)
    print(f"plan view  {png}")
    return 0


def _build(args: argparse.Namespace) -> int:
    from tracks.catalog import bundled_dir, write_track
    from tracks.thunderhill import build_thunderhill_west

    builders = {"thunderhill_west": build_thunderhill_west}
    if args.name not in builders:
        raise CliError(f"no survey builder for {args.name!r}; known: {', '.join(builders)}")
    track, report = builders[args.name](args.source)
    out = Path(args.out) if args.out else bundled_dir()
    toml_path = write_track(track, out, altitude_datum_m=round(report.altitude_datum_m, 3))
    print("\n".join(_summary(track)))
    print(f"rigid fit  rotation {report.fit_rotation_deg:.3f} deg, translation "
          f"({report.fit_translation_m[0]:.2f}, {report.fit_translation_m[1]:.2f}) m, "
          f"RMS {report.fit_rms_m:.2f} m over the RTK centre trace")
    print(f"elevation  {report.elevation_points} RTK points, datum {report.altitude_datum_m:.2f} m")
    print(f"written    {toml_path}")
    return 0
