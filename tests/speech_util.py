"""Test helper: synthesise real speech with espeak-ng and convert it with sox to 16 kHz mono 16-bit WAV."""
from __future__ import annotations

import pathlib
import shutil
import subprocess

import pytest

NUMBER_TO_WORDS = {"0": "zero", "1": "one", "2": "two", "3": "three", "4": "four", "5": "five", "6": "six",
                   "7": "seven", "8": "eight", "9": "nine"}


def require_espeak() -> None:
    """Skips the calling test when espeak-ng or sox is not installed (CI installs both)."""
    for tool in ("espeak-ng", "sox"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} is not installed (apt install espeak-ng sox)")


def synthesize(text: str, out_path: pathlib.Path, voice: str = "en-us", speed_wpm: int = 130,
               word_gap_10ms: int = 0, pad_s: float = 0.5, noise_vol: float = 0.003) -> pathlib.Path:
    """Speaks ``text`` into ``out_path`` as 16 kHz mono int16 WAV with ``pad_s`` of silence at both ends.

    Low white noise (``noise_vol`` of full scale) is mixed in, as a real microphone always has some;
    digitally silent gaps are unlike anything the acoustic model was trained on."""
    require_espeak()
    out_path = pathlib.Path(out_path)
    raw = out_path.with_suffix(".espeak.wav")
    subprocess.run(["espeak-ng", "-v", voice, "-s", str(speed_wpm), "-g", str(word_gap_10ms), "-w", str(raw), text],
                   check=True, capture_output=True)
    speech = out_path.with_suffix(".speech.wav")
    # -R: sox's dither is seeded the same every run (else the WAV, and what the recogniser hears, varies)
    subprocess.run(["sox", "-R", str(raw), "-r", "16000", "-c", "1", "-b", "16", "-e", "signed-integer", str(speech),
                    "pad", str(pad_s), str(pad_s)], check=True, capture_output=True)
    raw.unlink()
    if noise_vol <= 0:
        speech.replace(out_path)
        return out_path
    duration_s = subprocess.run(["soxi", "-D", str(speech)], check=True, capture_output=True, text=True).stdout
    noise = out_path.with_suffix(".noise.wav")
    subprocess.run(["sox", "-R", "-n", "-r", "16000", "-c", "1", "-b", "16", "-e", "signed-integer", str(noise),
                    "synth", duration_s.strip(), "whitenoise", "vol", str(noise_vol)], check=True, capture_output=True)
    subprocess.run(["sox", "-R", "-m", str(speech), str(noise), "-b", "16", str(out_path)], check=True,
                   capture_output=True)
    speech.unlink()
    noise.unlink()
    return out_path


def concatenate(parts: list[pathlib.Path], out_path: pathlib.Path, gap_s: float = 1.0) -> pathlib.Path:
    """Joins 16 kHz WAV files with ``gap_s`` of silence between them."""
    require_espeak()
    silence = out_path.with_suffix(".gap.wav")
    subprocess.run(["sox", "-R", "-n", "-r", "16000", "-c", "1", "-b", "16", "-e", "signed-integer", str(silence),
                    "trim", "0", str(gap_s)], check=True, capture_output=True)
    args: list[str] = []
    for i, p in enumerate(parts):
        if i:
            args.append(str(silence))
        args.append(str(p))
    subprocess.run(["sox", "-R", *args, str(out_path)], check=True, capture_output=True)
    silence.unlink()
    return out_path


def word_accuracy(reference: str, hypothesis: str) -> float:
    """1 − word error rate (Levenshtein over words), floored at 0."""
    ref, hyp = reference.split(), hypothesis.split()
    d = list(range(len(hyp) + 1))
    for i, r in enumerate(ref, 1):
        prev, d[0] = d[0], i
        for j, h in enumerate(hyp, 1):
            prev, d[j] = d[j], min(d[j] + 1, d[j - 1] + 1, prev + (r != h))
    return max(0.0, 1.0 - d[len(hyp)] / max(1, len(ref)))
