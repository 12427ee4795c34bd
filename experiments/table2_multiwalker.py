"""Table II: curriculum strategies on the MultiWalker pool (target: 3 walkers, PettingZoo defaults).

Default size (fits a session on a 2-core CPU): 15 000 env steps per seed, seeds 0,1,2, timeout
scaled from the paper's 300 to 50 episodes (random-ish early policies fall within ~70 steps, so
an episode is short), evaluation every 25 episodes with 3 episodes per pool task. A paper-size
run needs millions of steps (a PPO run in a PettingZoo PR needed 6M to reach positive return).

    python experiments/table2_multiwalker.py [--smoke] [--budget-steps N] [--seeds 0,1,2]
"""

from _curriculum_table import main

if __name__ == "__main__":
    main("table2_multiwalker", "multiwalker-curriculum",
         ["complexity", "random", "parameter", "reverse", "target"],
         dict(budget_steps=15000, seeds=(0, 1, 2), eval_every=25, eval_episodes=3,
              timeout=50, window=20),
         __doc__)
