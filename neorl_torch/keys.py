"""TensorDict keys shared by the env, the agents, the learners and the baselines.

Every module imports its keys from here rather than retyping strings.
"""

#: Flat float32 observation [B, 4 + 5 C] (layout in ``WaterWorldEnv``'s docstring).
OBSERVATION = "observation"
#: Agent centre [B, 2] (px, local to the world) and velocity [B, 2] (px/s).
AGENT_POSITION = "agent_position"
AGENT_VELOCITY = "agent_velocity"
#: Creep centres [B, C, 2] (px), velocities [B, C, 2] (px/s), kinds [B, C] (0 green, 1 red).
CREEP_POSITION = "creep_position"
CREEP_VELOCITY = "creep_velocity"
CREEP_KIND = "creep_kind"
#: Events of the step that led to this state: creep caught [B, C] (bool), every creep's position
#: [B, C, 2] and kind [B, C] at the catch test (before its respawn), board reset [B] (bool).
CAUGHT = "caught"
CONTACT_POSITION = "contact_position"
CONTACT_KIND = "contact_kind"
BOARD_RESET = "board_reset"

#: Sub-tensordict of the next state: values at the end of the step *before* a restart (tasks
#: that restart the agent on success, like the water maze, put e.g. the arrival position and
#: image here, so the transition into the goal can be learned even though the agent was moved).
PRE_RESET = "pre_reset"

# ---- the water maze (neorl_torch.envs.watermaze), besides AGENT_POSITION, AGENT_VELOCITY and
# BOARD_RESET (there: the agent was restarted) ----
#: Rendered arena, float32 [B, 1, H, W] in [0, 1]; the platform is not drawn.
PIXELS = "pixels"
#: The platform's centre [B, 2] (px), for analysis only: a learner must not read it.
PLATFORM_POSITION = "platform_position"
#: The agent reached the platform in this step [B] (bool).
REACHED = "reached"
#: Steps of the current trial, counting this one [B] (int64); see ``WaterMazeTorchEnv``.
TRIAL_STEPS = "trial_steps"

ACTION = "action"
REWARD = "reward"
DONE = "done"
TERMINATED = "terminated"
NEXT = "next"

#: Keys of the structured world state the neoRL agent reads.
STATE_KEYS = (AGENT_POSITION, AGENT_VELOCITY, CREEP_POSITION, CREEP_VELOCITY, CREEP_KIND)
#: Keys of the step's events.
EVENT_KEYS = (CAUGHT, CONTACT_POSITION, CONTACT_KIND, BOARD_RESET)
