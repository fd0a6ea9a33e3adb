"""quatanim: keyframe animation interpolation with quaternions.

Reads glTF 2.0 and CSV keyframes, converts rotations to sign-consistent unit quaternions,
resamples them (slerp or squad) and writes animated glTF.

Kept import-light on purpose: the CLI runs thousands of times in build systems, so this
module imports nothing heavy. Import the submodules you need (`quatanim.quat`,
`quatanim.convert`, `quatanim.interp`, `quatanim.model`, `quatanim.io`).
"""

__version__ = "0.1.0"
