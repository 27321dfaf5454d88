// A node:test reporter that prints nothing until the run ends, then each
// failed test's file, name and error message. `npm test` runs it after
// the TAP reporter, so the failures are the last lines of a long run's
// output: a CI log cut to its head and tail still says what failed and why.

function messageOf(error) {
  // node:test wraps a test's own error as the cause of an ERR_TEST_FAILURE.
  const cause = error?.cause ?? error;
  const text = cause?.message ?? String(cause);
  return text.length > 2000 ? `${text.slice(0, 2000)}…` : text;
}

export default async function* failureSummary(source) {
  const failures = [];
  for await (const event of source) {
    if (event.type !== 'test:fail') continue;
    const { name, file, details } = event.data;
    // A suite or file fails with its failed test: report the test only.
    if (details?.error?.failureType === 'subtestsFailed') continue;
    failures.push({ name, file, message: messageOf(details?.error) });
  }
  if (failures.length === 0) return;
  yield `\n# ${failures.length} failed:\n`;
  for (const f of failures) {
    yield `# - ${f.file ? `${f.file.split('/').pop()}: ` : ''}${f.name}\n`;
    for (const line of f.message.split('\n')) yield `#     ${line}\n`;
  }
}
