"""The world layer: tabular MDP arrays and planners (`mdp`), the paper's grid world (`gridworld`),
the change schedules (`schedules`) and the successor-slot worlds (`slots`).  Imports only `bbn.io`."""
