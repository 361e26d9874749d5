# `dexgen show-state`: the mesh folder and the state sampler (dexgen.scene.state.SceneConfig);
# every missing key takes its default (Dex-Net 2.0's state sampler).
{}
