"""The onboard daemon: one long-running process per robot."""
