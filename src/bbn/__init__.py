"""Bellmanian Bandit Network (Bureau & Sebag, 2014): a reproduction artifact.

The modules, from the bottom up: `mdp` (arrays, planning), `gridworld` (the world),
`schedules` (changes), `equations` (the paper's equations), `agents`, `runner`
(the one run loop), `io` (data files), `cli`.
"""

__version__ = "0.1.0"
