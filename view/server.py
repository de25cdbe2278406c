"""The page: a viser server on a thread of its own, drawing the newest :class:`Frame` it was offered.

Live, the flight calls :meth:`ViewServer.offer` (store a reference, set an event: it never blocks, never
waits for a browser and never raises for one); the view thread draws the newest frame at most
``rate_hz`` times a second and drops the ones in between. A slow or absent browser only makes viser's
own thread queue or drop messages: nothing of it reaches the caller of ``offer``.

Replaying, :class:`view.replay.Replay` gives a frame at any time; the page gets a time slider and
play / pause, whose callbacks move the replay and nothing else.

The page keeps its state readable: an element ``#formation-view-state`` holds the drawn frame as JSON
(``data-state``: time, positions, phase, level, counts of the objects in the scene), which the browser
test compares with the run directory, and the scene's nodes are named ``/vehicles/<sysid>``,
``/obstacles/<k>``, ``/waypoints/<k>``.

Read-only: no GUI input of the live page exists, and the only inputs of the replay page (slider,
buttons) move the replay. The view holds no link to any vehicle (``view`` imports no ``gcs``, ``sim``
or ``mavio``), so nothing a browser sends can reach one.
"""

from __future__ import annotations

import collections
import html
import json
import logging
import math
import threading
import time
from typing import Any

import numpy as np

from view.frame import Frame
from view.scene import Scene

log = logging.getLogger(__name__)

LEADER_RGB = (230, 60, 40)
FOLLOWER_RGB = (40, 110, 230)
OBSTACLE_RGB = (110, 110, 110)
INFLATED_RGB = (250, 170, 60)
WAYPOINT_RGB = {"reached": (60, 180, 75), "current": (250, 200, 0), "pending": (170, 170, 200)}
HUMAN_RGB = (200, 0, 200)
STATE_ELEMENT_ID = "formation-view-state"
MANY_VEHICLES = 20  # above: followers as one instanced mesh, no per-vehicle labels
MAX_TRAIL_SEGMENTS = 4000  # trail segments per frame in all (a fleet of 200 keeps 20 samples each)
MAX_TABLE_ROWS = 20
MAX_PLOT_EDGES = 40  # more edges: the plot shows their envelope (max and min error) against the bounds
PLOT_WINDOW_S = 60.0  # the edge plot shows the last minute (live), or the minute up to the slider (replay)


class ViewError(RuntimeError):
    """The view could not start (port taken, viser missing)."""


class ViewServer:
    """``with ViewServer(scene, host, port) as v: v.offer(frame)``; ``v.url`` is the page."""

    def __init__(self, scene: Scene, host: str, port: int, *, rate_hz: float = 10.0, trail_s: float = 8.0,
                 title: str = "formation", replay: Any = None) -> None:
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.scene = scene
        self.host, self.requested_port = host, port
        self.rate_hz, self.trail_s, self.title = rate_hz, trail_s, title
        self.replay = replay
        self._latest: Frame | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._server: Any = None
        self._trail: collections.deque[tuple[float, np.ndarray]] = collections.deque()
        self._plot_hist: collections.deque[tuple[float, np.ndarray]] = collections.deque()
        self._drawn = 0  # frames drawn (the page's state says so too)
        self._offered = 0
        self._wp_state: list[str] = []
        self._last_plot_wall = 0.0
        self._draw_lock = threading.Lock()  # the view thread and the replay's slider callback both draw

    # -- life ---------------------------------------------------------------------------------
    def __enter__(self) -> ViewServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def port(self) -> int:
        return int(self._server.get_port()) if self._server is not None else self.requested_port

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    @property
    def frames_drawn(self) -> int:
        return self._drawn

    def start(self) -> None:
        try:
            import viser
        except ImportError as exc:  # a dependency of the package: only a broken install lacks it
            raise ViewError(f"the view needs viser ({exc}); reinstall the package") from exc
        server = viser.ViserServer(host=self.host, port=self.requested_port, verbose=False)
        if self.requested_port and server.get_port() != self.requested_port:
            # viser moves on to the next free port by itself; a page somewhere else than asked is not
            # what the operator typed (and another view may be on that port): refuse instead
            got = server.get_port()
            server.stop()
            raise ViewError(f"--view {self.host}:{self.requested_port}: port in use (viser offered {got}); "
                            "choose another port")
        self._server = server
        self._build_static()
        if self.replay is not None:
            self._build_replay_controls()
            self._draw(self.replay.frame_at(self.replay.t0_s))
        else:
            self._thread = threading.Thread(target=self._loop, name="formation-view", daemon=True)
            self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None
        if self._server is not None:
            self._server.stop()
            self._server = None

    # -- the flight's side ----------------------------------------------------------------------
    def offer(self, frame: Frame) -> None:
        """Hand the newest frame over; returns at once (a reference store and an event)."""
        self._latest = frame
        self._offered += 1
        self._wake.set()

    # -- the view thread --------------------------------------------------------------------------
    def _loop(self) -> None:
        period = 1.0 / self.rate_hz
        drawn: Frame | None = None
        while not self._stop.is_set():
            self._wake.wait(1.0)
            self._wake.clear()
            frame = self._latest
            if frame is None or frame is drawn or self._stop.is_set():
                continue
            t0 = time.monotonic()
            try:
                self._draw(frame)
            except Exception:  # a drawing bug must not end the view silently, nor reach the flight
                log.exception("view: drawing a frame failed")
            drawn = frame
            self._stop.wait(max(0.0, period - (time.monotonic() - t0)))

    # -- the scene --------------------------------------------------------------------------------
    def _build_static(self) -> None:
        s, sv = self.scene, self._server
        sv.scene.set_up_direction("+z")  # ENU: z up
        # no shadows: in a browser without a GPU (software WebGL) they were most of the page's CPU, on the
        # machine the flight runs on
        sv.scene.configure_default_lights(enabled=True, cast_shadow=False)
        # the whole workspace in view, from the south-west and above (the paper's figures' angle)
        c, r = s.workspace_center_m, s.workspace_radius_m
        target = s.waypoints_m.mean(axis=0) if len(s.waypoints_m) else c  # where the formation flies
        # looking a little right of the route: the control panel covers the page's right third
        sv.initial_camera.look_at = (float(target[0] + 0.12 * r), float(target[1] - 0.12 * r), float(target[2]))
        sv.initial_camera.position = (float(target[0] - 0.45 * r), float(target[1] - 0.6 * r),
                                      float(target[2] + 0.4 * r))
        sv.initial_camera.up = (0.0, 0.0, 1.0)
        sv.gui.configure_theme(control_width="large")
        for k, (c, r) in enumerate(zip(s.obstacle_centers_m, s.obstacle_radii_m, strict=True)):
            sv.scene.add_icosphere(f"/obstacles/{k}", radius=float(r), color=OBSTACLE_RGB, position=tuple(c),
                                   cast_shadow=False, receive_shadow=False)
            sv.scene.add_icosphere(f"/inflated/{k}", radius=float(r + s.inflation_m), color=INFLATED_RGB,
                                   position=tuple(c), opacity=0.18, cast_shadow=False, receive_shadow=False)
        sv.scene.add_icosphere("/workspace", radius=s.workspace_radius_m, color=(120, 160, 220),
                               position=tuple(s.workspace_center_m), wireframe=True, opacity=0.25,
                               cast_shadow=False, receive_shadow=False)
        # the floor: a grid as wide as the workspace sphere where it meets the floor plane
        half = math.sqrt(max(s.workspace_radius_m ** 2 - (s.floor_z_m - s.workspace_center_m[2]) ** 2, 1.0))
        sv.scene.add_grid("/floor", width=2 * half, height=2 * half, cell_size=1.0, section_size=5.0,
                          position=(float(s.workspace_center_m[0]), float(s.workspace_center_m[1]), s.floor_z_m))
        self._wp = []
        for k, w in enumerate(s.waypoints_m):
            self._wp.append(sv.scene.add_icosphere(f"/waypoints/{k}", radius=0.6, color=WAYPOINT_RGB["pending"],
                                                   position=tuple(w), cast_shadow=False, receive_shadow=False))
            sv.scene.add_icosphere(f"/waypoints/{k}/tolerance", radius=s.waypoint_tolerance_m,
                                   color=WAYPOINT_RGB["pending"], opacity=0.08, cast_shadow=False,
                                   receive_shadow=False)
            sv.scene.add_label(f"/waypoints/{k}/label", f"w{k + 1}", position=(0.0, 0.0, 0.6))
        self._wp_state = ["pending"] * len(s.waypoints_m)
        self._veh = []
        self._leader = 0  # the vehicle drawn as the leader
        self._batch = None
        start = s.waypoints_m[0] if len(s.waypoints_m) else s.workspace_center_m
        many = s.n_vehicles > MANY_VEHICLES
        for k, sysid in enumerate(s.sysids if not many else s.sysids[:1]):
            leader = k == 0
            h = sv.scene.add_icosphere(f"/vehicles/{sysid}", radius=s.vehicle_radius_m * (1.3 if leader else 1.0),
                                       color=LEADER_RGB if leader else FOLLOWER_RGB, position=tuple(start),
                                       visible=False, cast_shadow=False, receive_shadow=False)
            self._veh.append(h)
            # a label of fixed screen size: at the workspace's scale a 0.4 m sphere is a few pixels
            sv.scene.add_label(f"/vehicles/{sysid}/label", f"leader {sysid}" if leader else str(sysid),
                               position=(0.0, 0.0, 0.9))
        if many:  # the followers as one instanced mesh: one message and one draw call per frame, not n
            import trimesh

            ball = trimesh.creation.icosphere(subdivisions=1, radius=s.vehicle_radius_m)
            m = s.n_vehicles - 1
            self._batch = sv.scene.add_batched_meshes_simple(
                "/vehicles/followers", np.asarray(ball.vertices, np.float32), np.asarray(ball.faces, np.uint32),
                batched_wxyzs=np.tile(np.array([1.0, 0.0, 0.0, 0.0], np.float32), (m, 1)),
                batched_positions=np.tile(np.asarray(start, np.float32), (m, 1)), batched_colors=FOLLOWER_RGB,
                cast_shadow=False, receive_shadow=False)
        n_obs = len(s.obstacle_radii_m)
        self._status = sv.gui.add_markdown(f"**{html.escape(self.title)}**: waiting for the first frame")
        with sv.gui.add_folder("Vehicles"):
            self._table = sv.gui.add_html(self._state_html(None, n_obs))
        with sv.gui.add_folder("Edge errors and bounds"):
            m = len(s.edge_i)
            series: list[dict[str, Any]] = [{"label": "t (s)"}]
            if m <= MAX_PLOT_EDGES:
                for e in range(m):
                    series.append({"label": f"e{s.sysids[s.edge_i[e]]}-{s.sysids[s.edge_j[e]]}",
                                   "stroke": _hex(_palette(e, m)), "width": 1.5})
            else:  # hundreds of curves are unreadable and megabytes a second: their envelope instead
                series += [{"label": f"max e of {m} edges", "stroke": "#36c", "width": 1.5},
                           {"label": f"min e of {m} edges", "stroke": "#3a3", "width": 1.5}]
            series += [{"label": "rho_up (max)", "stroke": "#d00", "dash": (6, 4), "width": 1.5},
                       {"label": "-rho_low (max)", "stroke": "#d00", "dash": (6, 4), "width": 1.5},
                       {"label": "rho_up (min)", "stroke": "#f80", "dash": (2, 3), "width": 1},
                       {"label": "-rho_low (min)", "stroke": "#f80", "dash": (2, 3), "width": 1}]
            # one point, not none: viser's chart keeps its zoom relative to the data's x span, and an empty
            # first data set makes that NaN for good (a blank chart)
            empty = tuple(np.zeros(1) for _ in series)
            self._plot = sv.gui.add_uplot(empty, tuple(series), title="edge error e (m) against its bounds",
                                          aspect=1.4, legend={"show": False},
                                          scales={"x": {"time": False}})

    def _state_html(self, f: Frame | None, n_obs: int) -> str:
        n_drawn = len(self._veh) + (self.scene.n_vehicles - 1 if self._batch is not None else 0)
        state: dict[str, Any] = {"drawn": self._drawn, "vehicles": n_drawn, "obstacles": n_obs,
                                 "waypoints": len(self.scene.waypoints_m), "sysids": list(self.scene.sysids)}
        rows = []
        if f is not None:
            state.update(t_s=f.t_s, clock=f.clock, source=f.source, phase=f.phase, level=f.level,
                         reasons=list(f.reasons), positions_m=np.round(f.positions_m, 4).tolist(),
                         waypoints_reached=list(f.waypoints_reached),
                         human_weight=f.human_weight, human_velocity_m_s=None if f.human_velocity_m_s is None
                         else np.round(f.human_velocity_m_s, 3).tolist())
            ratio = f.edge_ratio
            state["max_bound_ratio"] = None if ratio is None or not len(ratio) else float(np.max(ratio))
            shown = f.vehicles
            if len(shown) > MAX_TABLE_ROWS:  # the operator's question at scale: which links are worst
                shown = tuple(sorted(shown, key=lambda r: (-_num(r.link_age_s), -_num(r.packet_loss)))[:MAX_TABLE_ROWS])
                rows.append(f"<tr><td colspan=5>the {MAX_TABLE_ROWS} oldest links of {len(f.vehicles)}</td></tr>")
            for row in shown:
                # nan: the source has no link to measure (the simulator's truth); inf: never heard
                age = ("-" if math.isnan(row.link_age_s) else f"{row.link_age_s:.2f} s"
                       if math.isfinite(row.link_age_s) else "never")
                loss = "-" if math.isnan(row.packet_loss) else f"{100 * row.packet_loss:.1f} %"
                rows.append(f"<tr><td>{row.sysid}</td><td>{html.escape(row.mode)}</td>"
                            f"<td>{'armed' if row.armed else 'disarmed'}</td><td>{age}</td><td>{loss}</td></tr>")
        body = "".join(rows) or "<tr><td colspan=5>no vehicle table from this source</td></tr>"
        return (f"<div id='{STATE_ELEMENT_ID}' data-state='{html.escape(json.dumps(state), quote=True)}'></div>"
                "<table style='width:100%;font-size:0.8em;border-collapse:collapse' id='formation-vehicles'>"
                "<tr><th>sysid</th><th>mode</th><th>armed</th><th>link age</th><th>loss</th></tr>"
                f"{body}</table>")

    def _draw(self, f: Frame) -> None:
        with self._draw_lock:
            self._draw_locked(f)

    def _draw_locked(self, f: Frame) -> None:
        s, sv = self.scene, self._server
        if sv is None:
            return
        p = np.asarray(f.positions_m, dtype=float)
        finite = np.all(np.isfinite(p), axis=1)
        if f.trail_m is not None:
            trail = np.asarray(f.trail_m, dtype=float)
        else:
            self._trail.append((f.t_s, p.copy()))
            while self._trail and (self._trail[0][0] < f.t_s - self.trail_s or self._trail[0][0] > f.t_s):
                self._trail.popleft()
            trail = np.stack([q for _, q in self._trail])
        with sv.atomic():
            for k, h in enumerate(self._veh):
                if finite[k]:
                    h.position = tuple(p[k])
                    h.visible = True
            if self._batch is not None:
                q = p[1:].astype(np.float32)
                self._batch.batched_positions = np.where(np.isfinite(q), q, np.float32(np.nan))
            if len(trail) > MAX_TRAIL_SEGMENTS // max(len(p), 1) + 1:  # a bounded message, whatever the fleet
                trail = trail[-(MAX_TRAIL_SEGMENTS // max(len(p), 1) + 1):]
            if len(trail) >= 2:
                seg = np.stack([trail[:-1], trail[1:]], axis=2).reshape(-1, 2, 3)  # (k-1)*n segments
                seg = seg[np.all(np.isfinite(seg), axis=(1, 2))]
                if len(seg):
                    sv.scene.add_line_segments("/trails", seg.astype(np.float32), colors=(90, 90, 90),
                                               thickness=0.04)
            ratio = f.edge_ratio
            i, j = s.edge_i, s.edge_j
            ok = finite[i] & finite[j]
            if np.any(ok):
                pts = np.stack([p[i], p[j]], axis=1)[ok].astype(np.float32)
                rs = ratio[ok] if ratio is not None else np.full(int(ok.sum()), np.nan)
                cols = ratio_rgb_array(rs)
                sv.scene.add_line_segments("/edges", pts, colors=np.repeat(cols[:, None, :], 2, axis=1),
                                           thickness=0.06)
            lead = int(f.leader) if 0 <= int(f.leader) < len(p) else 0
            if lead != self._leader and self._batch is None and lead < len(self._veh):
                self._mark_leader(lead)
            if f.human_velocity_m_s is not None and finite[lead]:
                u = np.asarray(f.human_velocity_m_s, dtype=float)
                tip = p[lead] + u * 2.0  # 2 s of the human's velocity
                sv.scene.add_line_segments("/human", np.array([[p[lead], tip]], dtype=np.float32),
                                           colors=HUMAN_RGB, thickness=0.08)
            for k, reached in enumerate(f.waypoints_reached[:len(self._wp)]):
                st = "reached" if reached else ("current" if k == f.current_waypoint else "pending")
                if st != self._wp_state[k]:
                    self._wp[k].color = WAYPOINT_RGB[st]
                    self._wp_state[k] = st
            self._drawn += 1
            self._status.content = self._status_md(f)
            self._table.content = self._state_html(f, len(s.obstacle_radii_m))
        self._update_plot(f)

    def _mark_leader(self, lead: int) -> None:
        """Another vehicle leads (a lost leader, on_vehicle_loss continue): colour and label it, and the old
        one as a follower (its sphere keeps its size)."""
        sv, sysids = self._server, self.scene.sysids
        old = self._leader
        self._veh[old].color = FOLLOWER_RGB
        sv.scene.add_label(f"/vehicles/{sysids[old]}/label", str(sysids[old]), position=(0.0, 0.0, 0.9))
        self._veh[lead].color = LEADER_RGB
        sv.scene.add_label(f"/vehicles/{sysids[lead]}/label", f"leader {sysids[lead]}", position=(0.0, 0.0, 0.9))
        self._leader = lead

    def _status_md(self, f: Frame) -> str:
        clock = "mission time" if f.clock == "mission" else "vehicle clock"
        lines = [f"**{html.escape(self.title)}** ({f.source}) &nbsp; t = **{f.t_s:.2f} s** ({clock})",
                 f"phase **{html.escape(f.phase or '-')}** &nbsp; supervisor **{f.level}**"]
        if f.reasons:
            lines.append("reasons: " + "; ".join(html.escape(r) for r in f.reasons))
        w = f.current_waypoint
        if f.waypoints_reached:
            lines.append(f"waypoint {'all reached' if w is None else f'{w + 1}/{len(f.waypoints_reached)}'}")
        if f.human_velocity_m_s is not None:
            u = f.human_velocity_m_s
            r = "-" if f.human_weight is None else f"{f.human_weight:.2f}"
            lines.append(f"human u = ({u[0]:+.2f}, {u[1]:+.2f}, {u[2]:+.2f}) m/s &nbsp; r(p) = **{r}**")
        ratio = f.edge_ratio
        if ratio is not None and np.any(np.isfinite(ratio)):  # nan: an edge not flown (after a re-plan)
            lines.append(f"max bound ratio **{float(np.nanmax(ratio)):.2f}**")
        return "  \n".join(lines)

    def _update_plot(self, f: Frame) -> None:
        e, lo, up = f.edge_error_m, f.edge_rho_low_m, f.edge_rho_up_m
        if e is None or lo is None or up is None:
            return
        if self.replay is not None:
            data = self.replay.plot_data(f.t_s, PLOT_WINDOW_S)
            if not data:
                return
        else:
            ev = np.asarray(e, float)
            ev = ev if len(ev) <= MAX_PLOT_EDGES else np.array([ev.max(), ev.min()])
            if not np.any(np.isfinite(up)):
                return
            row = np.concatenate([ev, [np.nanmax(up), -np.nanmax(lo), np.nanmin(up), -np.nanmin(lo)]])
            self._plot_hist.append((f.t_s, row))
            while self._plot_hist and (self._plot_hist[0][0] < f.t_s - PLOT_WINDOW_S
                                       or self._plot_hist[0][0] > f.t_s):
                self._plot_hist.popleft()
            now = time.monotonic()
            if now - self._last_plot_wall < 0.5:  # the plot is the heaviest message: 2 Hz is enough to read
                return
            self._last_plot_wall = now
            t = np.array([x for x, _ in self._plot_hist])
            vals = np.stack([r for _, r in self._plot_hist], axis=1)
            data = (t, *vals)
        self._plot.data = tuple(np.asarray(d, dtype=np.float64) for d in data)

    # -- replay -----------------------------------------------------------------------------------
    def _build_replay_controls(self) -> None:
        rp, sv = self.replay, self._server
        with sv.gui.add_folder("Replay"):
            self._slider = sv.gui.add_slider("t (s)", min=rp.t0_s, max=rp.t1_s, step=rp.step_s, initial_value=rp.t0_s)
            self._play = sv.gui.add_button("play")
            self._pause = sv.gui.add_button("pause")
            self._speed = sv.gui.add_slider("speed (x)", min=0.25, max=8.0, step=0.25, initial_value=1.0)
        self._playing = threading.Event()

        @self._slider.on_update
        def _(_: Any) -> None:  # the slider moves the replay, and nothing else
            self._draw(rp.frame_at(float(self._slider.value)))

        @self._play.on_click
        def _(_: Any) -> None:
            if self._slider.value >= rp.t1_s:
                self._slider.value = rp.t0_s
            self._playing.set()

        @self._pause.on_click
        def _(_: Any) -> None:
            self._playing.clear()

        self._thread = threading.Thread(target=self._replay_loop, name="formation-view-replay", daemon=True)
        self._thread.start()

    def seek(self, t_s: float) -> None:
        """Replay: move the slider (and so the page) to ``t_s``."""
        self._slider.value = min(max(float(t_s), self.replay.t0_s), self.replay.t1_s)

    def _replay_loop(self) -> None:
        period = 1.0 / self.rate_hz
        while not self._stop.is_set():
            if not self._playing.wait(0.2):
                continue
            t = float(self._slider.value) + period * float(self._speed.value)
            if t >= self.replay.t1_s:
                t = self.replay.t1_s
                self._playing.clear()
            self._slider.value = t  # its on_update draws
            self._stop.wait(period)


def ratio_rgb_array(ratio: np.ndarray) -> np.ndarray:
    """Each edge's colour, (m, 3) uint8: green (0: on d*) through yellow to red (1: on the bound and
    beyond); grey where unknown."""
    r = np.asarray(ratio, dtype=float)
    known = np.isfinite(r)
    c = np.clip(np.where(known, r, 0.0), 0.0, 1.0)
    out = np.stack([255 * np.minimum(1.0, 2 * c), 255 * np.minimum(1.0, 2 * (1 - c)), np.full_like(c, 40.0)], axis=1)
    out[~known] = 150.0
    return out.astype(np.uint8)


def _palette(k: int, m: int) -> tuple[int, int, int]:
    import colorsys

    r, g, b = colorsys.hsv_to_rgb(k / max(m, 1), 0.75, 0.85)
    return int(255 * r), int(255 * g), int(255 * b)


def _hex(rgb: tuple[int, int, int]) -> str:
    return f"#{rgb[0]:02x}{rgb[1]:02x}{rgb[2]:02x}"


def _num(x: float) -> float:
    """For sorting: nan (not measured) last, inf (never heard) first."""
    return -1.0 if math.isnan(x) else x
