"""pmx motion library: the ``Motion`` reference, its npz file, readers, resampling, FK, contacts.

    from pmx import motion
    m = motion.load_motion("clip.csv", fps=60, target_fps=50)   # or a .npz
    m.save("clip.npz")
    d = motion.default_motion()                                  # bundled synthetic default
    lib = motion.load_library(["clips/"], input_fps=60)          # many clips at the control rate
"""

from pmx.motion.build import motion_from_trajectory, resample_motion, root_trajectory
from pmx.motion.contacts import ContactConfig, derive_contacts
from pmx.motion.format import Motion, MotionFileError, check_control_rate_motion, load, save
from pmx.motion.library import MotionLibrary, MotionLibraryError, clip_sha256, load_library, motion_files
from pmx.motion.readers import load_motion, read_unitree_csv
from pmx.motion.stats import motion_summary
from pmx.motion.synthetic import default_motion

__all__ = [
    "ContactConfig", "Motion", "MotionFileError", "MotionLibrary", "MotionLibraryError",
    "check_control_rate_motion", "clip_sha256", "default_motion", "derive_contacts", "load",
    "load_library", "load_motion", "motion_files", "motion_from_trajectory", "motion_summary",
    "read_unitree_csv", "resample_motion", "root_trajectory", "save",
]
