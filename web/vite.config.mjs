// The dashboard's bundle: web/index.html and web/src/ with three.js and dagre from node_modules,
// written to $CELLVISOR_WEB_OUT (web/CMakeLists.txt sets it to the build tree's
// share/cellvisor/web). Relative asset paths, so the files work under any web root.
import { defineConfig } from "vite";

export default defineConfig({
  root: import.meta.dirname,
  base: "./",
  logLevel: "warn",
  build: {
    outDir: process.env.CELLVISOR_WEB_OUT || "dist",
    emptyOutDir: true,
    chunkSizeWarningLimit: 2000,
    sourcemap: false,
  },
});
