"""The MDP around the simulator, one stage per module in step order: commands → actions (FTG + IK) →
terrain stage → randomization → observations → rewards → terminations."""
