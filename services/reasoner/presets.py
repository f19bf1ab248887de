"""Endpoint presets for OpenAI-compatible vision-language servers (``reasoner.preset``).

A preset fills base URL, model, the environment variable that holds the key and the structured
output mode; any field set in config, environment or flags overrides it. Model names change
over time: check the provider's model list (on Volcengine Ark the model may also be an
``ep-...`` endpoint id).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Preset:
    base_url: str
    model: str
    api_key_env: str | None
    response_format: str  # auto | json_schema | json_object | none
    notes: str


PRESETS: dict[str, Preset] = {
    "doubao": Preset(
        "https://ark.cn-beijing.volces.com/api/v3",
        "doubao-1-5-vision-pro-32k-250115",
        "ARK_API_KEY",
        "json_object",
        "the paper's model (Doubao-1.5-vision-pro) on Volcengine Ark",
    ),
    "openai": Preset(
        "https://api.openai.com/v1", "gpt-4o-mini", "OPENAI_API_KEY", "json_schema", "OpenAI; strict JSON-schema output"
    ),
    "qwen": Preset(
        "https://dashscope.aliyuncs.com/compatible-mode/v1",
        "qwen-vl-max",
        "DASHSCOPE_API_KEY",
        "json_object",
        "Qwen-VL on Alibaba Cloud DashScope (compatible mode)",
    ),
    "vllm": Preset(
        "http://127.0.0.1:8000/v1",
        "Qwen/Qwen2.5-VL-7B-Instruct",
        None,
        "json_schema",
        "a local vLLM server (vllm serve MODEL); guided JSON decoding",
    ),
    "ollama": Preset(
        "http://127.0.0.1:11434/v1", "qwen2.5vl:7b", None, "auto", "a local Ollama server (OpenAI-compatible /v1)"
    ),
    "llamacpp": Preset(
        "http://127.0.0.1:8080/v1",
        "local",
        None,
        "auto",
        "a local llama.cpp llama-server started with a vision projector (--mmproj)",
    ),
}
