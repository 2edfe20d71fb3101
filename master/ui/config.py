"""Settings of the operator page, read from the ``[ui]`` section of the config file."""

from __future__ import annotations

from dataclasses import dataclass

from common.config import Section

ENVIRONMENTS = ("none", "apartment", "city", "dawn", "forest", "lobby", "night", "park",
                "studio", "sunset", "warehouse")


@dataclass(frozen=True)
class UiConfig:
    """Typed ``[ui]`` section. Every key is optional; the defaults are these values."""

    separate_process: bool = True
    """Run the page in a child process (no GIL sharing with the simulation loop)."""
    host: str = "127.0.0.1"
    """Interface the web server binds (keep the loopback unless you mean otherwise)."""
    port: int = 8080
    """Requested port; viser moves to the next free one if it is taken."""
    title: str = "Quadrotor teleoperation"
    render_hz: float = 36.0
    """Rate of the render thread: drone, phantom, rotors, cameras."""
    image_hz: float = 10.0
    """Rate of the two top-view images (B, C) and the error plot (D)."""
    status_hz: float = 5.0
    """Rate of the status text."""
    error_window_s: float = 20.0
    """Time span of the position-error plot (D)."""
    trail_points: int = 400
    """Bounded length of each trail (virtual, phantom)."""
    trail_step_m: float = 0.03
    """A trail point is added when the vehicle has moved this far."""
    image_px: int = 240
    """Width and height of each top-view image, pixels."""
    follow_span_m: float = 3.0
    """Width of the ground covered by the vehicle-following top view (B)."""
    chase_distance_m: float = 2.0
    """Chase camera: distance behind the virtual drone."""
    chase_height_m: float = 1.2
    """Chase camera: height above the virtual drone."""
    rotor_visual_gain: float = 0.04
    """Drawn rotor spin rate = gain × commanded speed (slowed so 30 Hz does not alias)."""
    goto_altitude_m: float = 1.0
    """Initial altitude of the click-to-fly slider."""
    arm_scale_m: float = 0.22
    """Drawn arm length (centre to rotor) of the virtual drone, m."""
    dark_mode: bool = False
    shadows: bool = False
    """Shadows from the default lights (a good height cue, but costly without a GPU)."""
    environment: str = "none"
    """HDRI environment light: "none" or one of viser's presets (e.g. "warehouse")."""

    @classmethod
    def from_section(cls, sec: Section) -> UiConfig:
        d = cls()
        return cls(
            separate_process=sec.bool("separate_process", d.separate_process),
            host=sec.str("host", d.host),
            port=sec.int("port", d.port, ge=0, lt=65536),
            title=sec.str("title", d.title),
            render_hz=sec.float("render_hz", d.render_hz, gt=0, le=240),
            image_hz=sec.float("image_hz", d.image_hz, gt=0, le=60),
            status_hz=sec.float("status_hz", d.status_hz, gt=0, le=60),
            error_window_s=sec.float("error_window_s", d.error_window_s, gt=0),
            trail_points=sec.int("trail_points", d.trail_points, ge=2),
            trail_step_m=sec.float("trail_step_m", d.trail_step_m, gt=0),
            image_px=sec.int("image_px", d.image_px, ge=64, le=2048),
            follow_span_m=sec.float("follow_span_m", d.follow_span_m, gt=0),
            chase_distance_m=sec.float("chase_distance_m", d.chase_distance_m, gt=0),
            chase_height_m=sec.float("chase_height_m", d.chase_height_m),
            rotor_visual_gain=sec.float("rotor_visual_gain", d.rotor_visual_gain, ge=0),
            goto_altitude_m=sec.float("goto_altitude_m", d.goto_altitude_m, gt=0),
            arm_scale_m=sec.float("arm_scale_m", d.arm_scale_m, gt=0),
            dark_mode=sec.bool("dark_mode", d.dark_mode),
            shadows=sec.bool("shadows", d.shadows),
            environment=sec.str("environment", d.environment, choices=ENVIRONMENTS),
        )
