# The LaViPlan reward R = R_format + R_planning, as used by `laviplan rft`.
# Load it in Python: laviplan.config.load_config(RewardsConfig, "configs/laviplan/default_rewards.yaml")
rewards:
  - name: format          # 1 iff <think>..</think><answer>[[x, y] x 20]</answer>
    weight: 1.0
    params: {num_points: 20}
  - name: planning        # -log(1 + ADE) - log(1 + FDE), pixels; floor = image diagonal
    weight: 1.0
    params: {units: px}
