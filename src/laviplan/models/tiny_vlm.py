"""A tiny, randomly initialised VLM of a real family, built offline (no network, no torchvision).

:func:`build_tiny_vlm` builds ``qwen2_vl``, ``qwen2_5_vl`` or ``mllama`` (Llama-3.2-Vision) from a
:class:`TinyVLMConfig`, with a byte-level BPE tokenizer trained on synthetic driving text (the
family's special tokens, a chat template and the think/answer tags), and saves model and processor
with ``save_pretrained``. The folder is a normal model folder: ``laviplan sft``, ``laviplan rft``
and ``laviplan eval roadwork --model`` take it as ``model.name_or_path``. Tests and the demo use it
because model weights cannot be downloaded everywhere.

Facts that shaped it (transformers 5, CPU): ``mrope_section`` must sum to half the attention head
size; the mllama vision validator insists on ``max_num_tiles=4`` and the text config needs an
explicit ``pad_token_id`` inside the vocabulary; the image-only processors of
:mod:`laviplan.models.vlm` replace the stock Qwen2-VL processor, whose video processor needs
torchvision.

What the image path carries (the vision-path check, :mod:`laviplan.eval.squares`: one square on a
112 x 112 image, the prompt always the same, tiny_sft's optimiser through ``laviplan sft``; steps to
90 % held-out accuracy, ``scripts/check_vision_path.py``):

- colour (*what*) was always read, in 25 steps (qwen2_vl and mllama);
- the quadrant (*where*) was not, with HF's settings. The tiny ViTs' features carry no absolute
  position (Qwen's vision tower has only a relative 2-D RoPE and no position embedding, in HF's
  classes), so a Qwen LM must read an image token's row and column from M-RoPE. HF's layout gives
  the width section the slowest frequencies, at most 0.0032 rad per token column at rope theta
  10,000 with section [4, 6, 6]: qwen2_vl reached 55 % in 400 steps. The tiny Qwen folders now
  interleave the frequencies (``mrope_frequencies``): the temporal section, constant within an
  image, takes the slowest, and height and width share the fastest (0.32 rad per column): 90 %
  within 175 steps. A text token has equal t, h and w positions, so it sees the same set of
  frequencies as before, only on other dimensions of a randomly initialised head; long completions
  are unaffected by construction. (A text rope theta of 10 also worked, 200 steps, and kept the
  ~300-token synth-road completions intact: parse rate 100 %, ADE 11.85 px against 11.88 px; but
  it changes every text frequency, so interleaving was chosen.)
- mllama splits a 112 x 112 image into 2 x 2 tiles of 56, so the quadrant *is* the tile, which only
  HF's zero-initialised tile-position gates could tell apart, and its vision tower was built at
  HF's init std 0.02 instead of ``initializer_range``: 25 % (chance) after 400 steps. Both fixed
  (``tile_gate`` 1.0, vision init ``initializer_range``): 100 steps.

A folder keeps the settings it was built with (config.json), so older tiny folders load unchanged.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from laviplan.answers import TAGS, format_completion
from laviplan.config import StrictModel
from laviplan.models.vlm import register_image_only_processors

logger = logging.getLogger(__name__)

__all__ = ["TINY_FAMILIES", "TinyVLMConfig", "build_tokenizer", "build_tiny_vlm"]

TINY_FAMILIES = ("qwen2_vl", "qwen2_5_vl", "mllama")
Family = Literal["qwen2_vl", "qwen2_5_vl", "mllama"]

QWEN_SPECIAL = [
    "<|endoftext|>",
    "<|im_start|>",
    "<|im_end|>",
    "<|vision_start|>",
    "<|vision_end|>",
    "<|image_pad|>",
    "<|video_pad|>",
]
MLLAMA_SPECIAL = [
    "<|begin_of_text|>",
    "<|end_of_text|>",
    "<|start_header_id|>",
    "<|end_header_id|>",
    "<|eot_id|>",
    "<|image|>",
    "<|finetune_right_pad_id|>",
    "<|python_tag|>",
]

# Chat templates. Content is either a string or a list of {"type": "image"|"text", ...} parts,
# which is what trl's prepare_multimodal_messages produces.
QWEN_CHAT_TEMPLATE = (
    "{%- for message in messages -%}"
    "{{ '<|im_start|>' + message['role'] + '\n' }}"
    "{%- if message['content'] is string -%}{{ message['content'] }}"
    "{%- else -%}{%- for part in message['content'] -%}"
    "{%- if part['type'] == 'image' -%}{{ '<|vision_start|><|image_pad|><|vision_end|>' }}"
    "{%- elif part['type'] == 'text' -%}{{ part['text'] }}{%- endif -%}"
    "{%- endfor -%}{%- endif -%}"
    "{{ '<|im_end|>\n' }}"
    "{%- endfor -%}"
    "{%- if add_generation_prompt -%}{{ '<|im_start|>assistant\n' }}{%- endif -%}"
)
MLLAMA_CHAT_TEMPLATE = (
    "{{ '<|begin_of_text|>' }}"
    "{%- for message in messages -%}"
    "{{ '<|start_header_id|>' + message['role'] + '<|end_header_id|>\n\n' }}"
    "{%- if message['content'] is string -%}{{ message['content'] }}"
    "{%- else -%}{%- for part in message['content'] -%}"
    "{%- if part['type'] == 'image' -%}{{ '<|image|>' }}"
    "{%- elif part['type'] == 'text' -%}{{ part['text'] }}{%- endif -%}"
    "{%- endfor -%}{%- endif -%}"
    "{{ '<|eot_id|>' }}"
    "{%- endfor -%}"
    "{%- if add_generation_prompt -%}"
    "{{ '<|start_header_id|>assistant<|end_header_id|>\n\n' }}{%- endif -%}"
)


class TinyVLMConfig(StrictModel):
    """Sizes of a tiny, randomly initialised VLM. The defaults keep a 2,000-sample SFT epoch at a
    few minutes on 2 CPU cores; the build itself takes well under a second."""

    family: Family = Field("qwen2_vl", description="model family: qwen2_vl, qwen2_5_vl or mllama")
    hidden_size: int = Field(128, gt=0, description="text hidden size")
    num_layers: int = Field(4, gt=0, description="text decoder layers")
    num_heads: int = Field(4, gt=0, description="text attention heads")
    num_kv_heads: int = Field(2, gt=0, description="text key/value heads (GQA)")
    intermediate_size: int = Field(256, gt=0, description="text MLP width")
    vision_hidden_size: int = Field(64, gt=0, description="vision tower width")
    vision_layers: int = Field(2, gt=0, description="vision tower depth")
    vision_heads: int = Field(4, gt=0, description="vision attention heads")
    patch_size: int = Field(14, gt=0, description="vision patch size in pixels")
    spatial_merge_size: int = Field(
        2,
        ge=1,
        description="qwen families: patches merged per side into one LM image token (the real models: 2). At 1 "
        "a 112 px picture is 8 x 8 patches of 14 px and 64 tokens, as at 2 when upscaled to 224 px, with a "
        "quarter of the patches for the tower to encode; the advisor's twin then read synth-bev worse (one seed of "
        "three blind: docs/notebook/2026-12-24_advisor_sip_dev_sweep.md)",
    )
    image_max_pixels: int = Field(
        224 * 140,
        gt=0,
        description="qwen families: images are resized to at most this many pixels (fewer tokens: a "
        "from-scratch tower learns faster; docs/notebook/2026-12-24_more_recipe_comments.md)",
    )
    image_min_pixels: int | None = Field(
        None,
        gt=0,
        description="qwen families: smaller images are upscaled to at least this many pixels (None: only to "
        "one merged token, 28 x 28); a 112 px BEV view at 16 tokens was never read, at 64 it was "
        "(docs/notebook/2026-12-24_more_recipe_comments.md)",
    )
    image_size: int = Field(56, gt=0, description="mllama: tile size in pixels (multiple of patch)")
    cross_attention_layers: list[int] | None = Field(
        None, description="mllama: indices of the cross-attention text layers (default: the last one)"
    )
    cross_attention_gate: float = Field(
        0.0, description="mllama: initial tanh gate of the cross-attention layers (0: closed, as in HF)"
    )
    tile_gate: float = Field(
        1.0,
        description="mllama: initial tanh gate of the tile-position embeddings (the gated position embedding, "
        "the pre- and post-tile embeddings). HF starts them at 0, and then nothing tells the tiles of an image "
        "apart: a 112 x 112 image is 2 x 2 tiles of 56, so the quadrant was invisible (held-out accuracy 25 % "
        "after 400 steps); at 1.0 the quadrant is read at 90 % within 250 steps",
    )
    mrope_frequencies: Literal["chunked", "interleaved"] = Field(
        "interleaved",
        description="qwen families: which M-RoPE section gets which rotary frequencies. An image token's row "
        "and column reach the LM only through M-RoPE (the tiny ViT's features carry no position). chunked "
        "(HF's layout): the temporal, height and width sections take the frequencies in order, fastest "
        "first, so width gets the slowest, at most 0.0032 rad per token column at theta 10,000 with section "
        "[4, 6, 6], and left looked like right (quadrant at 55 % after 400 steps). interleaved: the temporal "
        "section (constant within an image) takes the slowest, which text needs to attend far back, and "
        "height and width share the fastest in turn (as Qwen3-VL's interleaved M-RoPE): 0.32 rad per column, "
        "quadrant at 90 % in 175 steps. Text tokens see the same set of frequencies either way. Written as "
        "HF's per-frequency rope factors (rope_type longrope, factor 1), so the HF classes are unchanged",
    )
    rope_theta: float = Field(10000.0, gt=0, description="rotary base of the text model")
    initializer_range: float = Field(
        0.2,
        gt=0,
        description="std of the random weights: HF's 0.02 suits widths of 1,000+, at width 128 the image "
        "path is too weak to learn in minutes (docs/notebook/2026-12-24_more_recipe_comments.md)",
    )
    vocab_size: int = Field(640, ge=300, description="BPE vocabulary size incl. special tokens")
    max_position_embeddings: int = Field(2048, gt=0, description="longest sequence")
    seed: int = Field(0, description="seed for the random weights")

    @model_validator(mode="after")
    def _check(self) -> "TinyVLMConfig":
        if self.hidden_size % self.num_heads:
            raise ValueError("hidden_size must be divisible by num_heads")
        if self.num_heads % self.num_kv_heads:
            raise ValueError("num_heads must be divisible by num_kv_heads")
        if (self.hidden_size // self.num_heads) % 2:
            raise ValueError("the attention head size (hidden_size / num_heads) must be even")
        if self.vision_hidden_size % self.vision_heads:
            raise ValueError("vision_hidden_size must be divisible by vision_heads")
        if self.family == "mllama" and self.image_size % self.patch_size:
            raise ValueError("image_size must be a multiple of patch_size for mllama")
        return self



def _tokenizer_corpus() -> list[str]:
    """Synthetic text the tiny BPE is trained on: prompts, reasoning words, coordinate lists."""
    import random

    rng = random.Random(0)
    words = (
        "the ego vehicle road lane work zone cones cone drum drums barrier barriers sign signs worker "
        "workers vehicle vehicles left right ahead straight curve curves gently sharply keep follow "
        "drive through around past blocked closed open narrow shifts shift to of in on at is are a an "
        "and with near far scene image pixels predict future trajectory points answer think format "
        "reason first then give exactly as x y coordinates origin top width height size lane "
        "marking construction traffic clear pathway path turn slow continue center middle no "
        "description objects day night rain urban highway"
    ).split()
    lines = [
        "You are a driving planner. The image is 640 x 360 pixels. Predict the ego vehicle's future "
        "trajectory as 20 points [[x, y], ...] in image pixels, near to far. First reason inside "
        "<think></think>, then answer inside <answer></answer>.",
    ]
    # Driving with Advice: the advisor's prompts, QA answers and motion primitives.
    advice = (
        "pedestrian pedestrians crossing oncoming parked stopped moving intersection four-way stop "
        "line route turns turning lanes change changes neighbouring direction should prepare speed "
        "up down keep its free proceed pass blocking cross bird's-eye view motion advisor primitive "
        "acceleration command go none what kind condition yes not for next do m/s m/s^2 metres "
        "Straight Left Right LeftChange RightChange Acc Dec Keep Stop"
    ).split()
    primitives = [f"<{d}, {v}>" for d in ("Straight", "Left", "Right", "LeftChange", "RightChange")
                  for v in ("Acc", "Dec", "Keep", "Stop")]
    lines.append("You are the motion advisor of the ego vehicle. The image is a bird's-eye view of the scene. "
                 "Give one motion primitive inside <answer></answer> as <Direction, Speed>.")
    for _ in range(200):
        lines.append(" ".join(rng.choice(advice + words) for _ in range(rng.randint(5, 15))) + ".")
        lines.append(format_completion(f"{rng.choice(advice)} {rng.choice(words)}", rng.choice(primitives)))
        lines.append(f"Ego speed {rng.randint(0, 20)}.{rng.randint(0, 9)} m/s, acceleration +0.{rng.randint(0, 9)} m/s^2.")
    for _ in range(400):
        lines.append(" ".join(rng.choice(words) for _ in range(rng.randint(5, 15))) + ".")
        pts = ", ".join(f"[{rng.randint(0, 1999)}, {rng.randint(0, 1199)}]" for _ in range(20))
        lines.append(format_completion(rng.choice(words), f"[{pts}]"))
    return lines


def build_tokenizer(family: str = "qwen2_vl", vocab_size: int = 640):
    """An offline byte-level BPE tokenizer with the family's special tokens and chat template.

    Digits are split one per token (like Qwen's tokenizer), so any coordinate can be written.
    """
    from tokenizers import AddedToken, Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    special = QWEN_SPECIAL if family.startswith("qwen") else MLLAMA_SPECIAL
    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.Sequence(
        [pre_tokenizers.Digits(individual_digits=True), pre_tokenizers.ByteLevel(add_prefix_space=False)]
    )
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=vocab_size,
        special_tokens=special,
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
        show_progress=False,
    )
    tok.train_from_iterator(_tokenizer_corpus(), trainer=trainer)
    # The tags are single, *non-special* tokens: decoding with skip_special_tokens keeps them.
    tok.add_tokens([AddedToken(t, special=False, normalized=False) for t in TAGS])
    if family.startswith("qwen"):
        fast = PreTrainedTokenizerFast(
            tokenizer_object=tok,
            eos_token="<|im_end|>",
            pad_token="<|endoftext|>",
            extra_special_tokens={"image_token": "<|image_pad|>", "video_token": "<|video_pad|>"},
        )
        fast.chat_template = QWEN_CHAT_TEMPLATE
    else:
        fast = PreTrainedTokenizerFast(
            tokenizer_object=tok,
            bos_token="<|begin_of_text|>",
            eos_token="<|eot_id|>",
            pad_token="<|finetune_right_pad_id|>",
            extra_special_tokens={"image_token": "<|image|>"},
        )
        fast.chat_template = MLLAMA_CHAT_TEMPLATE
    fast.padding_side = "left"
    return fast


def _text_sizes(cfg: TinyVLMConfig, tokenizer) -> dict[str, int]:
    """The language-model sizes every tiny family shares."""
    return dict(
        vocab_size=len(tokenizer),
        hidden_size=cfg.hidden_size,
        intermediate_size=cfg.intermediate_size,
        num_hidden_layers=cfg.num_layers,
        num_attention_heads=cfg.num_heads,
        num_key_value_heads=cfg.num_kv_heads,
        max_position_embeddings=cfg.max_position_embeddings,
        initializer_range=cfg.initializer_range,
    )


def mrope_parameters(theta: float, section: list[int], layout: str, max_positions: int) -> dict:
    """The text ``rope_parameters`` of a Qwen M-RoPE model with ``section`` = [t, h, w] (summing to
    half the head size). ``chunked`` is HF's default rope. ``interleaved`` reorders the same
    frequencies ``theta ** (-i / half)``: the t section gets the ``t`` slowest, h and w take the
    others in turn from the fastest; HF's longrope ``short_factor`` (= ``long_factor``, factor 1,
    attention factor 1) is the per-frequency divisor that puts each frequency on its dimension.

    >>> p = mrope_parameters(10000.0, [2, 3, 3], "interleaved", 2048)
    >>> [round(1 / (f * 10000.0 ** (i / 8)), 4) for i, f in enumerate(p["short_factor"])]
    [0.001, 0.0003, 1.0, 0.1, 0.01, 0.3162, 0.0316, 0.0032]
    """
    if layout == "chunked":
        return {"rope_type": "default", "rope_theta": theta, "mrope_section": section}
    t, h, w = section
    half = t + h + w
    freqs = [theta ** (-i / half) for i in range(half)]
    fast, quota, spatial = freqs[: h + w], [h, w], ([], [])
    for f in fast:  # alternate height and width, fastest first, until each has its share
        k = 0 if (quota[0] >= quota[1] and quota[0]) or not quota[1] else 1
        spatial[k].append(f)
        quota[k] -= 1
    target = freqs[h + w :] + spatial[0] + spatial[1]
    factors = [1.0 / (f * theta ** (i / half)) for i, f in enumerate(target)]
    return {"rope_type": "longrope", "rope_theta": theta, "mrope_section": section, "short_factor": factors,
            "long_factor": factors, "factor": 1.0, "attention_factor": 1.0,
            "original_max_position_embeddings": max_positions}


def _qwen_model_and_processor(cfg: TinyVLMConfig, tokenizer):
    import transformers as tf
    from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import Qwen2VLImageProcessorPil

    from laviplan.config import ConfigError

    head = cfg.hidden_size // cfg.num_heads
    half = head // 2
    t = half // 4
    mrope = [t, (half - t) // 2, half - t - (half - t) // 2]  # must sum to head_dim / 2
    ids = {k: tokenizer.convert_tokens_to_ids(k) for k in QWEN_SPECIAL}
    text = dict(
        **_text_sizes(cfg, tokenizer),
        rope_parameters=mrope_parameters(cfg.rope_theta, mrope, cfg.mrope_frequencies,
                                         cfg.max_position_embeddings),
        bos_token_id=ids["<|endoftext|>"],
        eos_token_id=ids["<|im_end|>"],
        pad_token_id=ids["<|endoftext|>"],
        tie_word_embeddings=True,
    )
    vision = dict(
        initializer_range=cfg.initializer_range,
        depth=cfg.vision_layers,
        num_heads=cfg.vision_heads,
        hidden_size=cfg.hidden_size if cfg.family == "qwen2_vl" else cfg.vision_hidden_size,
        patch_size=cfg.patch_size,
        spatial_merge_size=cfg.spatial_merge_size,
        temporal_patch_size=2,
    )
    if cfg.family == "qwen2_vl":
        vision.update(embed_dim=cfg.vision_hidden_size, mlp_ratio=2)
        config_cls, model_cls = tf.Qwen2VLConfig, tf.Qwen2VLForConditionalGeneration
    else:
        vision.update(
            intermediate_size=2 * cfg.vision_hidden_size,
            out_hidden_size=cfg.hidden_size,
            window_size=cfg.patch_size * cfg.spatial_merge_size * 4,
            fullatt_block_indexes=[cfg.vision_layers - 1],
        )
        config_cls, model_cls = tf.Qwen2_5_VLConfig, tf.Qwen2_5_VLForConditionalGeneration
    config = config_cls(
        text_config=text,
        vision_config=vision,
        image_token_id=ids["<|image_pad|>"],
        video_token_id=ids["<|video_pad|>"],
        vision_start_token_id=ids["<|vision_start|>"],
        vision_end_token_id=ids["<|vision_end|>"],
        tie_word_embeddings=True,
    )
    model = model_cls(config)
    factor = cfg.patch_size * cfg.spatial_merge_size
    min_pixels = max(factor * factor, cfg.image_min_pixels or 0)
    if min_pixels > cfg.image_max_pixels:
        raise ConfigError(f"image_min_pixels={cfg.image_min_pixels} is above image_max_pixels={cfg.image_max_pixels}")
    image_processor = Qwen2VLImageProcessorPil(
        size={"shortest_edge": min_pixels, "longest_edge": cfg.image_max_pixels},
        patch_size=cfg.patch_size,
        merge_size=cfg.spatial_merge_size,
        temporal_patch_size=2,
    )
    procs = register_image_only_processors()
    processor = procs[config.model_type](image_processor=image_processor, tokenizer=tokenizer,
                                         chat_template=tokenizer.chat_template)
    return model, processor


def _mllama_model_and_processor(cfg: TinyVLMConfig, tokenizer):
    import transformers as tf
    from transformers.models.mllama.image_processing_pil_mllama import MllamaImageProcessorPil

    ids = {k: tokenizer.convert_tokens_to_ids(k) for k in MLLAMA_SPECIAL}
    vision = dict(
        hidden_size=cfg.vision_hidden_size,
        num_hidden_layers=cfg.vision_layers,
        num_global_layers=1,
        attention_heads=cfg.vision_heads,
        intermediate_size=2 * cfg.vision_hidden_size,
        vision_output_dim=2 * cfg.vision_hidden_size,
        intermediate_layers_indices=[0],
        initializer_range=cfg.initializer_range,
        image_size=cfg.image_size,
        patch_size=cfg.patch_size,
        max_num_tiles=4,
    )
    text = dict(
        **_text_sizes(cfg, tokenizer),
        cross_attention_layers=cfg.cross_attention_layers or [cfg.num_layers - 1],
        rope_parameters={"rope_type": "default", "rope_theta": cfg.rope_theta},
        bos_token_id=ids["<|begin_of_text|>"],
        eos_token_id=ids["<|eot_id|>"],
        pad_token_id=ids["<|finetune_right_pad_id|>"],
    )
    config = tf.MllamaConfig(vision_config=vision, text_config=text, image_token_index=ids["<|image|>"])
    model = tf.MllamaForConditionalGeneration(config)
    import torch

    gates = {"cross_attn_attn_gate": cfg.cross_attention_gate, "cross_attn_mlp_gate": cfg.cross_attention_gate,
             "gated_positional_embedding.gate": cfg.tile_gate, "tile_positional_embedding.gate": cfg.tile_gate}
    with torch.no_grad():
        for name, param in model.named_parameters():
            for suffix, value in gates.items():
                if name.endswith(suffix):
                    param.fill_(value)
    image_processor = MllamaImageProcessorPil(
        size={"height": cfg.image_size, "width": cfg.image_size}, max_image_tiles=4
    )
    processor = tf.MllamaProcessor(image_processor=image_processor, tokenizer=tokenizer,
                                   chat_template=tokenizer.chat_template)
    return model, processor


def build_tiny_vlm(cfg: TinyVLMConfig | None = None, out: str | os.PathLike | None = None):
    """Build a tiny random VLM of ``cfg.family`` with its processor; save both to ``out`` if given.

    Returns ``(model, processor)``. Offline and torchvision-free. The folder loads back with
    :func:`load_vlm` / :func:`load_processor` (or the plain Auto classes once
    :func:`register_image_only_processors` has run).

    >>> model, proc = build_tiny_vlm(TinyVLMConfig(family="qwen2_vl", hidden_size=32, num_layers=1))
    >>> type(model).__name__, proc.tokenizer.eos_token
    ('Qwen2VLForConditionalGeneration', '<|im_end|>')
    """
    import torch

    cfg = cfg or TinyVLMConfig()
    t0 = time.perf_counter()
    tokenizer = build_tokenizer(cfg.family, cfg.vocab_size)
    torch.manual_seed(cfg.seed)
    if cfg.family == "mllama":
        model, processor = _mllama_model_and_processor(cfg, tokenizer)
    else:
        model, processor = _qwen_model_and_processor(cfg, tokenizer)
    model.generation_config.eos_token_id = tokenizer.eos_token_id
    model.generation_config.pad_token_id = tokenizer.pad_token_id
    model.generation_config.bos_token_id = tokenizer.bos_token_id
    model.generation_config.do_sample = False
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        model.save_pretrained(out)
        processor.save_pretrained(out)
        n = sum(p.numel() for p in model.parameters())
        (out / "README.md").write_text(
            f"# tiny {cfg.family}\n\nRandomly initialised {type(model).__name__} "
            f"({n / 1e6:.2f} M parameters) built offline by `laviplan model tiny`.\n"
            "Not a pretrained model: use it to test the training code path.\n\n"
            f"```json\n{cfg.model_dump_json(indent=2)}\n```\n"
        )
    logger.info("built tiny %s in %.2f s", cfg.family, time.perf_counter() - t0)
    return model, processor

