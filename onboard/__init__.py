"""onboard: an onboard planner for e-pucks that clear obstructions by pushing objects.

Implements the system of Redpath, "Experience Based Action Planning for Environmental
Manipulation in Autonomous Robotic Systems": the e-puck model and the object-interaction
protocol of §4.3, Transplanted Tree Search (TTS) and its experience-biased variant
(EBTTS) of §3.1, and the daemon that runs them on each robot.

This package is what runs on a robot; it never imports ``sim_hw``.
"""

__version__ = "0.1.0"
__all__ = ["__version__"]
