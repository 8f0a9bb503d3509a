"""One renderer for both simulators, drawn from the common state, and video files.

Both environments hand the same thing to ``Renderer.frame``: each agent's ``AgentState``
(its vehicle and the vehicles it perceives, in the common frame of ``common``), so a SUMO
frame and a highway-env frame of the same scene are drawn by the same code and can be
compared side by side. The picture follows highway-env's look: the road seen from above,
the leftmost lane on top, driving to the right, ``SCALE`` pixels per metre; one row per
agent, centred on it (agents spread over hundreds of metres, more than one picture of
readable cars holds). Agents have their own colours (numbered), background vehicles are
light blue; an agent outside a row is an arrow at the edge of its lane.
Vehicles beyond every agent's perception are not drawn: the SUMO environment reads only
those (one context subscription per agent), and the twin is drawn by the same rule.

``render_mode="human"`` shows the frames in a pygame window, in both simulators; without a
display (no ``DISPLAY`` or ``WAYLAND_DISPLAY`` on Linux, ``SDL_VIDEODRIVER`` unset) the
window opens on SDL's ``dummy`` driver, so the mode works headless (Gymnasium's
``check_env`` makes a ``"human"`` env). sumo-gui is a separate option (``gui=True``).
``write_video`` writes frames as a GIF (Pillow) or mp4 (imageio-ffmpeg, the ``video``
extra) through imageio. This module draws states and knows no policy: episodes are filmed
through the one episode runner (``sumo_grid.rollout.video``, ``sumo-grid-video``).
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from sumo_grid.atomic import write_with_atomic
from sumo_grid.envs.state import AgentState
from sumo_grid.scenario.model import Scenario

SCALE = 5.0
"""Pixels per metre (highway-env's viewer uses 5.5)."""
WIDTH = 1000
"""Frame width in pixels: 200 m of road at ``SCALE``."""
TITLE_HEIGHT = 14
MARGIN = 6
ROAD, VERGE, LINE, OTHER = (100, 100, 100), (70, 110, 70), (255, 255, 255), (100, 200, 255)
AGENT_COLOURS = ((50, 200, 0), (255, 150, 0), (200, 60, 200), (255, 230, 0), (230, 50, 50),
                 (0, 160, 160), (160, 110, 60), (255, 120, 180))
DASH, DASH_PERIOD = 3.0, 12.0
"""Lane separators: 3 m stripes every 12 m, fixed to the road so they move past."""


class Renderer:
    """Draws frames of a scenario's road from the agents' states (see the module doc)."""

    def __init__(self, scenario: Scenario, width: int = WIDTH, scale: float = SCALE) -> None:
        self.lanes = scenario.lanes
        self.lane_width = scenario.network.lane_width
        self.length = scenario.population.vtype.length
        self.car_width = scenario.population.vtype.width
        self.perception2 = scenario.observation.perception ** 2
        self.width, self.scale = width, scale
        self.row_height = TITLE_HEIGHT + 2 * MARGIN + round(self.lanes * self.lane_width * scale)
        start = scenario.population.spawn_min + width / scale / 2
        self.centres = [start] * len(scenario.agent_names)
        self._window: Any = None
        self._clock: Any = None
        self.window_size: tuple[int, int] | None = None
        """(width, height) of the open window; ``None`` before ``show``."""

    def _px(self, centre: float, x: float, y: float) -> tuple[float, float]:
        left = centre - self.width / self.scale / 2
        # Common frame: y to the driver's right, leftmost lane centre at 0: top of the row.
        return ((x - left) * self.scale,
                TITLE_HEIGHT + MARGIN + (y + self.lane_width / 2) * self.scale)

    def _vehicle(self, draw: ImageDraw.ImageDraw, centre: float, row: np.ndarray,
                 fill: tuple) -> None:
        x, y, vx, vy = row[:4]
        heading = math.atan2(vy, vx) if vx * vx + vy * vy > 1e-6 else 0.0
        c, s = math.cos(heading), math.sin(heading)
        hl, hw = self.length / 2, self.car_width / 2
        corners = [(x + c * dl - s * dw, y + s * dl + c * dw)
                   for dl, dw in ((hl, hw), (hl, -hw), (-hl, -hw), (-hl, hw))]
        draw.polygon([self._px(centre, *p) for p in corners], fill=fill, outline=(0, 0, 0))

    def _road(self, draw: ImageDraw.ImageDraw, centre: float) -> None:
        top = TITLE_HEIGHT + MARGIN
        bottom = self.row_height - MARGIN
        draw.rectangle((0, top, self.width, bottom), fill=ROAD)
        draw.line((0, top, self.width, top), fill=LINE, width=2)
        draw.line((0, bottom, self.width, bottom), fill=LINE, width=2)
        left = centre - self.width / self.scale / 2
        first = math.floor(left / DASH_PERIOD) * DASH_PERIOD
        starts = np.arange(first, left + self.width / self.scale + DASH_PERIOD, DASH_PERIOD)
        for k in range(1, self.lanes):
            y = top + k * self.lane_width * self.scale
            for x0 in starts:
                a, _ = self._px(centre, x0, 0.0)
                b, _ = self._px(centre, x0 + DASH, 0.0)
                draw.line((a, y, b, y), fill=LINE, width=1)

    def _background(self, alive: list[tuple[int, AgentState]]) -> list[np.ndarray]:
        """Every vehicle some live agent perceives, once (agents see each other too)."""
        egos = np.array([s.ego[:2] for _, s in alive]).reshape(-1, 2)
        seen: set[tuple[int, int]] = set()
        rows = []
        for _, state in alive:
            if not len(state.others):
                continue
            d = state.others[:, :2] - state.ego[:2]
            for row in state.others[(d * d).sum(axis=1) < self.perception2]:
                key = (round(row[0] * 20), round(row[1] * 20))
                if key in seen or (len(egos) and np.min(np.abs(egos - row[:2]).sum(1)) < 0.5):
                    continue
                seen.add(key)
                rows.append(row)
        return rows

    def frame(self, states: Mapping[str, AgentState], agents: Sequence[str],
              title: str = "") -> np.ndarray:
        """An RGB frame (H x W x 3, uint8): one row per agent in ``agents``, centred on it.

        ``agents`` fixes each agent's row, colour and number (the env's ``possible_agents``);
        a row of an agent that is done stays where the agent was last seen.
        """
        alive = [(k, states[a]) for k, a in enumerate(agents)
                 if a in states and states[a].status == "alive"]
        background = self._background(alive)
        half = self.width / self.scale / 2
        image = Image.new("RGB", (self.width, self.row_height * len(agents)), VERGE)
        for k, name in enumerate(agents):
            state = states.get(name)
            if state is not None and state.status == "alive":
                self.centres[k] = float(state.ego[0])
            centre = self.centres[k]
            row = Image.new("RGB", (self.width, self.row_height), VERGE)
            draw = ImageDraw.Draw(row)
            self._road(draw, centre)
            for vehicle in background:
                if abs(vehicle[0] - centre) <= half + self.length:
                    self._vehicle(draw, centre, vehicle, OTHER)
            for j, other in alive:
                colour = AGENT_COLOURS[j % len(AGENT_COLOURS)]
                x, y = other.ego[:2]
                if abs(x - centre) <= half + self.length:
                    self._vehicle(draw, centre, other.ego, colour)
                    px, py = self._px(centre, x, y)
                    draw.text((px - 3, py - 6), str(j), fill=(0, 0, 0))
                else:  # off the picture: an arrow at the edge, pointing to where it is
                    _, py = self._px(centre, x, y)
                    edge, tip = ((self.width - 2, self.width - 14) if x > centre else (2, 14))
                    draw.polygon([(edge, py), (tip, py - 6), (tip, py + 6)], fill=colour,
                                 outline=(0, 0, 0))
            status = "" if state is None or state.status == "alive" else f" ({state.status})"
            label = f"{title}   {k}: {name}{status}" if title else f"{k}: {name}{status}"
            draw.text((4, 2), label.strip(), fill=(255, 255, 255))
            image.paste(row, (0, k * self.row_height))
        return np.asarray(image, dtype=np.uint8).copy()

    def show(self, frame: np.ndarray, fps: float) -> None:
        """Show ``frame`` in a pygame window, at most ``fps`` frames a second."""
        import pygame

        if self._window is None:
            if headless():
                os.environ["SDL_VIDEODRIVER"] = "dummy"  # an off-screen window, no display
            pygame.display.init()
            pygame.display.set_caption("sumo_grid")
            self._window = pygame.display.set_mode((frame.shape[1], frame.shape[0]))
            self._clock = pygame.time.Clock()
        pygame.event.pump()
        self._window.blit(pygame.surfarray.make_surface(frame.swapaxes(0, 1)), (0, 0))
        self.window_size = self._window.get_size()
        pygame.display.flip()
        self._clock.tick(fps)

    def close(self) -> None:
        """Close the window, if one was opened."""
        if self._window is not None:
            import pygame

            pygame.display.quit()
            self._window = self.window_size = None


def headless() -> bool:
    """Whether a pygame window has no display to go to (Linux without X11 or Wayland, and no
    SDL video driver chosen by the user)."""
    return (sys.platform.startswith("linux") and not os.environ.get("SDL_VIDEODRIVER")
            and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")))


def save_strip(frames: Sequence[np.ndarray], path: str | Path) -> Path:
    """Stack frames top to bottom into one PNG: an episode at a glance, or the same
    scene in both simulators, one above the other."""
    if not len(frames):
        raise ValueError("no frames to save; render with render_mode='rgb_array' first")
    path = Path(path)
    strip = Image.fromarray(np.concatenate(list(frames), axis=0))
    write_with_atomic(path, lambda tmp: strip.save(tmp, format="PNG"))
    return path


def write_video(frames: Sequence[np.ndarray], path: str | Path, fps: float = 4.0) -> Path:
    """Write frames as a video chosen by ``path``'s suffix: ``.gif`` (Pillow) or ``.mp4``
    (needs imageio-ffmpeg: ``pip install "sumo_grid[video]"``)."""
    import imageio.v3 as iio

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        # GIF durations are whole centiseconds; loop=0 repeats forever.
        options: dict[str, Any] = {"duration": round(1000 / fps / 10) * 10, "loop": 0}
    elif suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise RuntimeError('mp4 needs imageio-ffmpeg: pip install "sumo_grid[video]", '
                               "or write a .gif") from None
        options = {"fps": fps, "plugin": "FFMPEG", "macro_block_size": 1}
    else:
        raise ValueError(f"{path.name}: write a .gif or an .mp4")
    stack = np.stack(list(frames))
    write_with_atomic(path, lambda tmp: iio.imwrite(tmp, stack, extension=suffix, **options))
    return path
