// A small synthetic street for the dynamicdepth tests, rendered by the real renderer with its
// default scene.
#pragma once

#include <cstdint>
#include <string>

#include "dynamicdepth/synth/synth.h"

namespace dd_test {

// `sequences` sequences of `frames` frames at width x height into dir (the renderer's split).
inline void render_street(const std::string& dir, int sequences, int frames, int width, int height,
                          uint64_t seed) {
  dd::synth::SynthOptions o;
  o.out_dir = dir;
  o.sequences = sequences;
  o.frames = frames;
  o.width = width;
  o.height = height;
  o.seed = seed;
  dd::synth::render_dataset(o);
}

}  // namespace dd_test
