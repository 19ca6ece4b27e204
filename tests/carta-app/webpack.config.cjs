// webpack 5 as react-scripts 5 configures it for CARTA (the version CARTA's lock file has,
// 5.78, whose top-level await is still an experiment that react-scripts leaves off): TypeScript
// through a loader, the package's worker (`new Worker(new URL(..., import.meta.url))`) and
// WebAssembly (`new URL(...)`) found by webpack itself, with nothing configured for them.
const path = require("path");

module.exports = {
  entry: "./src/index.tsx",
  output: { path: path.resolve(__dirname, "dist"), filename: "app.js", clean: false },
  resolve: { extensions: [".tsx", ".ts", ".js"] },
  // tsc checks first (`npm run build`); the loader only transpiles.
  module: { rules: [{ test: /\.tsx?$/, loader: "ts-loader", exclude: /node_modules/, options: { transpileOnly: true, compilerOptions: { noEmit: false } } }] },
  devtool: false,
  performance: { hints: false },
};
