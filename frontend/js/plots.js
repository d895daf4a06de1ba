// Every plot of the app through one function, so that none goes without axis titles and units:
// Plotly.js 3 reads an axis title only as {text}, and a plain string is silently dropped.

export function draw(element, traces, { x, y, title = "", layout = {} }) {
  const axis = (text, extra = {}) => ({ ...extra, title: { text } });
  Plotly.react(element, traces, {
    margin: { t: title ? 40 : 20, r: 10 }, ...layout,
    title: title ? { text: title, font: { size: 13 } } : undefined,
    xaxis: axis(x, layout.xaxis), yaxis: axis(y, layout.yaxis),
  }, { responsive: true });
}
