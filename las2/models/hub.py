"""Resolving a weights argument to a local file (optional Hugging Face download)."""

from __future__ import annotations

from pathlib import Path

from las2.errors import CheckpointError
from las2.models.records import all_records


def official_files() -> dict[str, tuple[str, str]]:
    """``{model name: (Hugging Face repository, checkpoint file)}`` for every record with an official release."""
    return {r.name: (r.hub_repo, r.official_file) for r in all_records() if r.official_file and r.hub_repo}


def resolve_weights(spec: str | Path) -> Path:
    """Turn a weights argument into a local checkpoint path.

    - a filesystem path: returned as is (must exist);
    - ``"hf:<owner>/<repo>/<file>"``: downloaded with ``huggingface_hub`` (optional dependency, cached by it);
      ``"hf:official/las2-m"`` is a shorthand for the authors' release.
    """
    text = str(spec)
    if text.startswith("hf:"):
        return _download(text[3:])
    path = Path(text).expanduser()
    if not path.is_file():
        raise CheckpointError(f"weights file not found: {path}")
    return path


def official_variant(spec: str | Path) -> str | None:
    """The model an ``hf:official/<variant>`` spec names (known without downloading), else None."""
    text = str(spec)
    if text.startswith("hf:official/"):
        variant = text[len("hf:official/") :]
        return variant if variant in official_files() else None
    return None


def _download(target: str) -> Path:
    if target.startswith("official/"):
        variant = target.split("/", 1)[1]
        files = official_files()
        if variant not in files:
            raise CheckpointError(f"no official checkpoint named {variant!r}; known: {', '.join(files)}")
        repo, filename = files[variant]
    else:
        parts = target.split("/")
        if len(parts) < 3:
            raise CheckpointError(f"expected hf:<owner>/<repo>/<file>, got hf:{target}")
        repo, filename = "/".join(parts[:2]), "/".join(parts[2:])
    try:
        from huggingface_hub import hf_hub_download
    except ImportError as exc:
        raise CheckpointError("downloading weights needs huggingface_hub: pip install 'las2[hub]'") from exc
    try:
        return Path(hf_hub_download(repo_id=repo, filename=filename))
    except Exception as exc:  # network errors, missing files, offline mode
        raise CheckpointError(f"could not fetch {filename} from {repo}: {exc}") from exc
