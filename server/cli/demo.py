"""`p3dtrack demo`: the README's main job, the whole loop on the embedded default."""

from __future__ import annotations

from pathlib import Path

import typer

EXPECTED_QUALITY = (
    "What to expect at this budget (5-15 minutes on 2 CPU cores, by CPU kind, the narrow network trained\n"
    "from scratch on 4 clips of 40 frames): on the held-out clip HOTA about 0.35-0.4, MOTA about 0.3-0.4,\n"
    "IDF1 about 0.5 (measured over nine runs: 0.35-0.39 / 0.32-0.42 / 0.50-0.54, 5-14 ID switches) and 3D\n"
    "centres at AbsRel about 0.15 (0.13-0.17, delta<1.25 0.70-0.81). The SfM labeller covers about a third of\n"
    "the tracks at this resolution. The `small` network of `make checkpoint` (64 clips, about two hours\n"
    "on 2 cores) reaches HOTA 0.72-0.74 on held-out clips. Its 3D association gains IDF1 over the same\n"
    "detections linked without 3D at five training draws (+1.45 on average on 12 held-out clips, +0.8\n"
    "to +1.8; about +2.2 on 24 more; the paper: +1.6), but little MOTA (+0.3; the paper: +1.1), and its\n"
    "3D centres beat the paper's SfM labels at three of the five (AbsRel 0.060-0.079 against 0.082):\n"
    "see bench/README.md."
)


def register(app: typer.Typer) -> None:
    @app.command()
    def demo(workdir: Path | None = typer.Option(None, help="Where the generated clips, the API key and the 3D scene "
                                                      "are written (default: demo/ under P3D_DATA_DIR, beside the "
                                                      "database)."),
             train_clips: int = typer.Option(4, min=1, help="Synthetic training clips (one more is held out)."),
             frames: int = typer.Option(40, min=8, help="Frames per clip."),
             steps: int = typer.Option(1000, min=1, help="At most this many training steps per stage (4 stages)."),
             net: str = typer.Option("tiny", help="Network width: tiny (every P3DTrack component, narrow layers: "
                                                  "learns within the CPU budget) or full (the paper's DLA-34)."),
             port: int = typer.Option(0, help="Port of the embedded server (0: any free port)."),
             serve: bool = typer.Option(False, help="Keep serving the web pages after the loop, until Ctrl-C.")) -> None:
        """Synthesise clips, pseudo-label them, train P3DTrack, track a held-out clip and evaluate it.

        Everything goes through the HTTP API of an embedded server (SQLite, local storage,
        in-process jobs), so the results stay browsable with `p3dtrack serve` afterwards.
        """
        import threading
        import time

        import httpx2
        import uvicorn
        from tqdm import tqdm

        from server.app import create_app
        from server.auth import create_team, issue_key
        from server.config import get_settings
        from server.db import migrate
        from server.db.models import Team
        from server.db.session import session_scope
        from server.demo import LoopConfig, ServiceClient, run_loop

        settings = get_settings()
        workdir = workdir or settings.data_dir / "demo"
        migrate.upgrade(settings.resolved_database_url)
        with session_scope() as session:
            from sqlalchemy import select

            team = session.scalar(select(Team).where(Team.name == "demo"))
            key = issue_key(session, team, "demo")[1] if team is not None else create_team(session, "demo")[1]

        server = uvicorn.Server(uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_level="warning"))
        thread = threading.Thread(target=server.run, daemon=True)
        thread.start()
        while not server.started:
            time.sleep(0.05)
        bound = server.servers[0].sockets[0].getsockname()[1]
        base = f"http://127.0.0.1:{bound}"
        typer.echo(f"Embedded P3DTrack service on {base} (database {settings.resolved_database_url})")

        bars: dict[int, tqdm] = {}

        seen: dict[int, tuple[int, str]] = {}

        def on_progress(job: dict) -> None:
            """One bar per job, redrawn only when its percentage or stage changes (keeps logs short)."""
            state = (round(100 * job["progress"]), job.get("stage") or "")
            if seen.get(job["id"]) == state:
                return
            seen[job["id"]] = state
            bar = bars.get(job["id"])
            if bar is None:
                bar = bars[job["id"]] = tqdm(total=100, desc=f"{job['kind']} job {job['id']}", unit="%",
                                             bar_format="{desc}: {percentage:3.0f}%|{bar}| {postfix} [{elapsed}]")
            bar.n = state[0]
            bar.set_postfix_str(state[1], refresh=False)
            bar.refresh()
            if job["state"] in ("succeeded", "failed", "cancelled"):
                bar.close()

        config = LoopConfig(train_clips=train_clips, frames=frames, net=net)
        config.train_overrides["max_steps"] = steps
        started = time.perf_counter()
        with httpx2.Client(base_url=base, headers={"Authorization": f"Bearer {key}"}, timeout=600) as http:
            result = run_loop(ServiceClient(http), workdir, config, typer.echo, on_progress)
            scene = workdir / f"run{result.run_id}-3d.html"
            response = http.get(f"/v1/viewer/runs/{result.run_id}/scene.html")
            if response.is_success:
                scene.write_bytes(response.content)

        typer.echo(f"\nDone in {time.perf_counter() - started:.0f} s ({', '.join(f'{k} {v:.0f} s' for k, v in result.seconds.items())})")
        figures = ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in result.metrics.items()
                            if k != "run_id")
        typer.echo(f"Held-out clip {result.heldout_clip_id}, run {result.run_id}: {figures}")
        typer.echo(EXPECTED_QUALITY)
        key_file = workdir / "api-key.txt"
        key_file.write_text(key + "\n")
        typer.echo(f"\nTeam 'demo' API key: {key_file} (paste it into the page's key box)")
        typer.echo(f"3D viewer, standalone file: {scene.resolve()}")
        typer.echo(f"3D viewer, live:            p3dtrack view run:{result.run_id}")
        if serve:
            typer.echo(f"Web pages: {base}/web/run.html?id={result.run_id}  (Ctrl-C stops)")
            try:
                thread.join()
            except KeyboardInterrupt:
                pass
        else:
            typer.echo(f"Web pages: run `p3dtrack serve`, then open "
                       f"http://127.0.0.1:8000/web/run.html?id={result.run_id}")
        server.should_exit = True
        thread.join(timeout=10)
