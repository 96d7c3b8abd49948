"""Robot motion: IK (pinocchio, damped least squares), ruckig trajectories (joint space, and
straight TCP lines while holding), keyposes from the teaching, collision checks (MuJoCo), a
collision-free joint path planner, and the bimanual executor."""
from .collision import Collision, CollisionChecker, HeldObject
from .errors import MotionError
from .executor import BimanualExecutor, ExecutionResult, Failure, KeyframeReport, execute
from .ik import ArmIK, IKResult, arm_solvers, down_pose, pose_error
from .linear import CartesianTrajectory, plan_linear
from .planner import JointPathPlanner, PlanQuery
from .keyposes import (ArmTarget, BimanualKeyframe, held_objects, keyframes_from_frames,
                       keyframes_from_object_poses, keypose_rotation, object_local_frames, scene_frames,
                       teaching_keyframes)
from .trajectory import JointLimits, JointTrajectory, plan_joint_trajectory, synchronize

__all__ = ["Collision", "CollisionChecker", "HeldObject", "MotionError", "BimanualExecutor", "ExecutionResult",
           "Failure", "KeyframeReport", "execute", "ArmIK", "IKResult", "arm_solvers", "down_pose", "pose_error",
           "ArmTarget", "BimanualKeyframe", "held_objects", "keyframes_from_frames", "keyframes_from_object_poses",
           "keypose_rotation", "object_local_frames", "scene_frames", "teaching_keyframes", "JointLimits",
           "JointTrajectory", "plan_joint_trajectory", "synchronize", "CartesianTrajectory", "plan_linear",
           "JointPathPlanner", "PlanQuery"]
