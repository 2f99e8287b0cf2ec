"""The case-based curriculum: cases and case files, their actions, the orchestrator that runs
them, the scripted waypoint follower, and curricula of stages (paper section 3.3)."""
